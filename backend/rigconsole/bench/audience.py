"""``rigconsole bench audience``: does the console's cost stay flat as its audience grows?

A real Janus (Debian's ``janus``) starts on loopback (bench/janus_proc.py) and ``rigconsole
serve`` runs as a subprocess configured to publish to it (bench/served.py). After initialize +
home, for each phase (1, 10 and 30 subscribers through Janus, then 1 and 10 direct peers: the
direct cap) the viewers watch for a window: aiortc receivers, n - 1 of them counting encoded
frames without decoding, in processes of at most ``AUDIENCE_PER_PROCESS``, and one more in a
process of its own decoding and reading the capture stamps for latency. The bench reads the
console's CPU (every process of its tree, /proc), Janus's CPU (separately), every subscriber's
frames per second per eye, the latency p50/p95 and the servo period p99 from the state. One
JSON line per phase; the last line is the summary with the issue's keys and targets as
booleans. All figures come from the same run.
"""

from __future__ import annotations

import argparse
import contextlib
import queue
import tempfile
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from rigconsole.bench import proctree
from rigconsole.bench.audience_watchers import WatchPlan, watch_in_process
from rigconsole.bench.janus_proc import LocalJanus, local_janus
from rigconsole.bench.served import OPERATOR, SUPERVISOR, ServerOptions, auth, home, serve

TARGETS = {"cpu_ratio_30_vs_1": 1.1, "fps_min": 25.0, "latency_ms_p95": 100.0, "p99_ms": 12.0}


def parse(argv: Sequence[str], quick: bool) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="rigconsole bench audience")
    p.add_argument("--seconds", type=float, default=6.0 if quick else 15.0, help="per phase")
    p.add_argument("--janus", default="1,10,30", help="subscriber counts through Janus")
    p.add_argument("--direct", default="1,10", help="direct peer counts (within the cap)")
    return p.parse_args(list(argv))


def config_toml(janus: LocalJanus, direct_cap: int) -> str:
    s = janus.secrets
    return f"""
[video]
max_viewers = {max(direct_cap + 2, 8)}
[video.max_viewers_per_role]
operator = 2
supervisor = {direct_cap}
[video.janus.max_viewers]
operator = 2
supervisor = 100
[[video.janus.servers]]
url = "{janus.url}"
api_secret = "{s.api_secret}"
admin_key = "{s.admin_key}"
room_secret = "{s.room_secret}"
room_pin = "{s.room_pin}"
"""


# ---- one phase -----------------------------------------------------------------------------
def _pct(values: list[float], q: float) -> float | None:
    return round(float(np.percentile(values, q)), 1) if values else None


# the audience that only counts frames runs in processes of at most this many subscribers,
# and the one that decodes and reads the capture stamps in a process of its own: 30 peers' SRTP
# and jitter buffers in one Python event loop lagged it by seconds, so the latency measured was
# the bench's own backlog, not Janus's path (a real audience is on other machines)
AUDIENCE_PER_PROCESS = 10


def _watch_all(plans: list[WatchPlan]) -> list[tuple[Any, Any, Any]]:
    started = []
    for plan in plans:
        started.append(watch_in_process(plan))
    for plan, (_proc, _out, ready) in zip(plans, started, strict=True):
        ready.wait(timeout=plan.timeout_s + 30)
    return started


def _collect(started: list[tuple[Any, Any, Any]], window_s: float) -> dict[str, Any]:
    subs: list[dict[str, Any]] = []
    errors: list[str] = []
    connected = 0
    for proc, out, _ready in started:
        try:
            seen = out.get(timeout=window_s + 120)
        except queue.Empty:
            seen = {"error": "a viewers' process did not report"}
        proc.join(timeout=30)
        subs += seen.get("subscribers", [])
        connected += int(seen.get("connected") or 0)
        got = seen.get("errors") or seen.get("error")
        errors += got if isinstance(got, list) else ([got] if got else [])
    return {"subscribers": subs, "connected": connected, "errors": errors[:5] or None}


def phase(
    url: str, server_pid: int, janus_pid: int, route: str, n: int, window_s: float
) -> dict[str, Any]:
    timeout_s = 60.0 + n
    # the counting audience connects first and counts over a longer window, so the decoding
    # subscriber's window (and the CPU samples) fall while all n watch
    audience = []
    for k in range(0, n - 1, AUDIENCE_PER_PROCESS):
        size = min(AUDIENCE_PER_PROCESS, n - 1 - k)
        audience.append(WatchPlan(url, SUPERVISOR, route, ["high"] * size, decoding=0,
                                  min_frames=5, window_s=window_s + 20.0,
                                  timeout_s=timeout_s))  # fmt: skip
    started = _watch_all(audience)
    decoding = WatchPlan(url, SUPERVISOR, route, ["high"], decoding=1, min_frames=5,
                         window_s=window_s, timeout_s=timeout_s)  # fmt: skip
    started += _watch_all([decoding])
    cpu0, jcpu0, t0 = proctree.cpu_s(server_pid), proctree.cpu_s(janus_pid), time.monotonic()
    time.sleep(max(1.0, window_s - 1.0))
    cpu1, jcpu1, t1 = proctree.cpu_s(server_pid), proctree.cpu_s(janus_pid), time.monotonic()
    state = httpx.get(f"{url}/api/state", headers=auth(OPERATOR), timeout=10).json()
    seen = _collect(started, window_s + 20.0)
    subs = seen.get("subscribers", [])
    fps = [min(s["fps_per_eye"]) for s in subs]
    latencies = [v for s in subs if s["decoded"] for v in s["latencies_ms"]]
    return {
        "phase": f"{route}_{n}",
        "route": route,
        "subscribers": n,
        "connected": seen["connected"],
        "watcher_processes": len(started),
        "console_cpu_frac": round((cpu1 - cpu0) / (t1 - t0), 3),
        "janus_cpu_frac": round((jcpu1 - jcpu0) / (t1 - t0), 3) if route == "janus" else None,
        "fps_min": min(fps) if fps else 0.0,
        "fps_mean": round(sum(fps) / len(fps), 1) if fps else 0.0,
        "latency_ms_p50": _pct(latencies, 50),
        "latency_ms_p95": _pct(latencies, 95),
        "period_ms_p99": state["loop"]["period_ms_p99"],
        "upstream_tracks": _upstream(state),
        "errors": seen["errors"],
    }


def _upstream(state: dict[str, Any]) -> Any:
    servers = (state.get("video") or {}).get("janus", {}).get("servers") or []
    return servers[0]["upstream_tracks"] if servers else None


def _ratio(a: float | None, b: float | None) -> float | None:
    return round(a / b, 2) if a is not None and b else None


def summary(rows: dict[str, dict[str, Any]], janus_counts: list[int]) -> dict[str, Any]:
    lo, hi = f"janus_{janus_counts[0]}", f"janus_{janus_counts[-1]}"
    janus_rows = [r for r in rows.values() if r["route"] == "janus"]
    fps_min = min((r["fps_min"] for r in janus_rows), default=None)
    p95s = [r["latency_ms_p95"] for r in janus_rows if r["latency_ms_p95"] is not None]
    ratio_j = _ratio(
        rows.get(hi, {}).get("console_cpu_frac"), rows.get(lo, {}).get("console_cpu_frac")
    )
    ratio_d = _ratio(
        rows.get("direct_10", {}).get("console_cpu_frac"),
        rows.get("direct_1", {}).get("console_cpu_frac"),
    )
    if len(janus_counts) < 2:
        ratio_j = None  # one audience size: nothing to compare
    p99 = rows.get(hi, {}).get("period_ms_p99")
    return {
        "bench": "audience",
        "janus.cpu_ratio_30_vs_1": ratio_j,
        "direct.cpu_ratio_10_vs_1": ratio_d,
        "janus.subscriber_fps_min": fps_min,
        "janus.latency_ms_p95": max(p95s) if p95s else None,
        "period_ms_p99_30_viewers": p99,
        "janus.cpu_frac": {
            k: r["janus_cpu_frac"] for k, r in rows.items() if r["route"] == "janus"
        },
        "console.cpu_frac": {k: r["console_cpu_frac"] for k, r in rows.items()},
        "targets": {
            "janus_cpu_ratio_le_1_1": ratio_j is not None
            and ratio_j <= TARGETS["cpu_ratio_30_vs_1"],
            "fps_min_ge_25": fps_min is not None and fps_min >= TARGETS["fps_min"],
            "latency_p95_le_100": bool(p95s) and max(p95s) <= TARGETS["latency_ms_p95"],
            "period_p99_le_12": p99 is not None and p99 <= TARGETS["p99_ms"],
        },
    }


def run(*, quick: bool = False, argv: Sequence[str] = ()) -> Iterator[dict[str, Any]]:
    args = parse(argv, quick)
    janus_counts = [int(x) for x in args.janus.split(",") if x]
    direct_counts = [int(x) for x in args.direct.split(",") if x]
    with (
        tempfile.TemporaryDirectory(prefix="rigconsole-audience-") as tmp,
        local_janus(Path(tmp) / "janus") as janus,
    ):
        opts = ServerOptions(
            viz=False, extra_toml=config_toml(janus, max(direct_counts, default=1))
        )
        with serve(opts) as served:
            home(served.url)
            _wait_janus(served.url)
            yield {"phase": "setup", "loadavg": _loadavg(), "janus_pid": janus.pid}
            rows: dict[str, dict[str, Any]] = {}
            plan = [("janus", n) for n in janus_counts] + [("direct", n) for n in direct_counts]
            for route, n in plan:
                row = phase(served.url, served.pid, janus.pid, route, n, args.seconds)
                rows[row["phase"]] = row
                yield row
                time.sleep(2.0)  # the last phase's subscriptions end
            yield {**summary(rows, janus_counts), "loadavg": _loadavg()}


def _wait_janus(url: str, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        video = httpx.get(f"{url}/api/video", headers=auth(SUPERVISOR), timeout=10).json()
        if video.get("janus", {}).get("up"):
            return
        time.sleep(0.5)
    raise RuntimeError(f"the console never published to Janus: {video.get('notice')}")


def _loadavg() -> str:
    with contextlib.suppress(OSError):
        return Path("/proc/loadavg").read_text().split(" ", 3)[:3].__str__()
    return ""
