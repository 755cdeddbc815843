"""A process tree read from ``/proc`` (Linux): the server process and all its descendants.

Used by the load and soak benches to measure the console from the outside, whatever the
console's own process layout (one process today, a web process and a control-core child
tomorrow): CPU seconds, resident memory, open file descriptors and threads summed over the tree.
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass
from pathlib import Path

CLK_TCK = os.sysconf("SC_CLK_TCK")
PAGE_BYTES = os.sysconf("SC_PAGE_SIZE")


def _stat_fields(pid: int) -> list[str] | None:
    """/proc/PID/stat after the command name (field 3 onwards), or None if it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return text.rsplit(")", 1)[1].split()


def tree_pids(root: int) -> list[int]:
    """``root`` and every live descendant (one pass over /proc, parents from field 4)."""
    children: dict[int, list[int]] = {}
    for entry in os.scandir("/proc"):
        if not entry.name.isdigit():
            continue
        fields = _stat_fields(int(entry.name))
        if fields is not None:
            children.setdefault(int(fields[1]), []).append(int(entry.name))
    out: list[int] = []
    todo = [root] if _stat_fields(root) is not None else []
    while todo:
        pid = todo.pop()
        out.append(pid)
        todo.extend(children.get(pid, ()))
    return out


def start_ticks(pid: int) -> int | None:
    """When the process started (clock ticks since boot; tells a reused pid apart)."""
    fields = _stat_fields(pid)
    return int(fields[19]) if fields is not None else None  # starttime: field 22


@dataclass(frozen=True)
class TreeSample:
    pids: int
    cpu_s: float  # user + system, including reaped children of live processes
    rss_bytes: int
    fds: int
    threads: int


def cpu_s(root: int) -> float:
    """CPU seconds (user + system) of the tree; reaped children count through their parent."""
    total = 0
    for pid in tree_pids(root):
        fields = _stat_fields(pid)
        if fields is not None:  # utime, stime, cutime, cstime: fields 14-17
            total += sum(int(v) for v in fields[11:15])
    return total / CLK_TCK


def sample(root: int) -> TreeSample:
    """CPU, RSS, open fds and threads summed over the tree (processes that vanish mid-read
    are skipped)."""
    pids = tree_pids(root)
    ticks = rss_pages = fds = threads = 0
    for pid in pids:
        fields = _stat_fields(pid)
        if fields is None:
            continue
        ticks += sum(int(v) for v in fields[11:15])
        threads += int(fields[17])  # num_threads: field 20
        rss_pages += int(fields[21])  # rss in pages: field 24
        with contextlib.suppress(OSError):
            fds += len(os.listdir(f"/proc/{pid}/fd"))
    return TreeSample(len(pids), ticks / CLK_TCK, rss_pages * PAGE_BYTES, fds, threads)
