"""``rigconsole bench soak [--minutes N]``: does the console leak under churn?

``rigconsole serve`` runs as a subprocess (its code chosen as in ``bench load``). For
``--minutes`` (default 30) the churn of bench/soak_churn.py runs against it: video viewers
joining and leaving every few seconds, 3D viewers coming and going, teleop sessions with the
lease passing between two operator connections, scans, plans executed, imports. Every
``--sample-s`` (default 60) the churn is quiesced (no client connected) and the server's
process tree is read from /proc: RSS, open fds, threads; beside them the SQLite files' sizes
(db, -wal) and the servo period p99 from the state.

Summary: ``rss_slope_mb_per_h`` (least squares after a warm-up of 5 minutes, or 1/3 of the
run when shorter), ``fd_growth`` and ``thread_growth`` (the median of the last three samples
minus that of the first three after warm-up: a thread still exiting from the last client does
not count), ``period_ms_p99_max`` (and its ratio to the first post-warm-up sample), with targets.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import queue
import threading
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from rigconsole.bench import proctree
from rigconsole.bench.served import OPERATOR, Served, ServerOptions, auth, home, serve
from rigconsole.bench.soak_churn import Churn, Gate, operator_cycle, video_churn, viz_churn

TARGET_SLOPE_MB_PER_H = 1.0
FD_TOLERANCE = 2  # e.g. a lazily opened SQLite or log file; sampled with no client connected
THREAD_TOLERANCE = 2  # e.g. a worker pool growing to its bound
P99_STEADY_RATIO = 2.0  # the worst sample against the first after warm-up


def parse(argv: Sequence[str], quick: bool) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="rigconsole bench soak")
    p.add_argument("--minutes", type=float, default=1.0 if quick else 30.0)
    p.add_argument("--sample-s", type=float, default=10.0 if quick else 60.0)
    p.add_argument("--warmup-min", type=float, default=None, help="default: min(5, run / 3)")
    p.add_argument("--server-cmd", default="", help="default: python -m rigconsole.cli serve")
    p.add_argument("--cwd", default=None, help="the server's working directory")
    p.add_argument("--server-pythonpath", default=None, help="the server's PYTHONPATH")
    p.add_argument("--time-scale", type=float, default=1.0)
    p.add_argument("--video-churners", type=int, default=2)
    p.add_argument("--viz-churners", type=int, default=1)
    p.add_argument(
        "--operator-steps",
        default="teleop,motion,housekeeping",
        help="the operator cycle's steps, comma-separated; empty: no operator",
    )
    return p.parse_args(list(argv))


def _file_bytes(path: Path) -> int:
    with contextlib.suppress(OSError):
        return path.stat().st_size
    return 0


async def _sample(srv: Served, http: httpx.AsyncClient, gate: Gate, t0: float) -> dict[str, Any]:
    quiet = await gate.quiesce(timeout_s=60.0)
    try:
        await asyncio.sleep(1.0)  # closed connections' teardown on the server
        tree = proctree.sample(srv.pid)
        state: dict[str, Any] = {}
        with contextlib.suppress(httpx.HTTPError, ValueError):
            state = (await http.get("/api/state")).json()
        loop = dict(state.get("loop") or {})
        video = state.get("video") or {}
    finally:
        gate.open.set()
    db = srv.db_path
    return {
        "t_min": round((time.monotonic() - t0) / 60, 3),
        "rss_mb": round(tree.rss_bytes / 2**20, 2),
        "fds": tree.fds,
        "threads": tree.threads,
        "pids": tree.pids,
        "cpu_s": round(tree.cpu_s, 1),
        "db_bytes": _file_bytes(db),
        "wal_bytes": _file_bytes(db.with_name(db.name + "-wal")),
        "period_ms_p99": loop.get("period_ms_p99"),
        "overruns": loop.get("overruns"),
        "quiet": quiet,
        # peers the server still holds with no viewer connected (should be 0)
        "video_peers": len(video["clients"]) if isinstance(video.get("clients"), list) else None,
    }


async def _soak(srv: Served, args: argparse.Namespace, out: queue.Queue[Any]) -> None:
    stop, gate, churn = asyncio.Event(), Gate(), Churn()
    url = srv.url
    steps = tuple(x for x in args.operator_steps.split(",") if x)
    tasks = [asyncio.create_task(operator_cycle(url, gate, stop, churn, steps))] if steps else []
    tasks += [asyncio.create_task(video_churn(url, gate, stop, churn, seed=i))
              for i in range(args.video_churners)]  # fmt: skip
    tasks += [asyncio.create_task(viz_churn(url, gate, stop, churn, seed=100 + i))
              for i in range(args.viz_churners)]  # fmt: skip
    t0 = time.monotonic()
    end = t0 + args.minutes * 60
    async with httpx.AsyncClient(base_url=url, headers=auth(OPERATOR), timeout=30) as http:
        out.put({"sample": 0, **await _sample(srv, http, gate, t0)})
        n = 1
        while time.monotonic() < end:
            await asyncio.sleep(max(0.0, min(t0 + n * args.sample_s, end) - time.monotonic()))
            out.put(
                {"sample": n, **await _sample(srv, http, gate, t0), "churn": dict(churn.counts)}
            )
            n += 1
    stop.set()
    with contextlib.suppress(TimeoutError):
        await asyncio.wait_for(asyncio.gather(*tasks, return_exceptions=True), 60)
    out.put({"churn": dict(churn.counts), "errors": churn.errors})


def _slope_per_h(t_min: list[float], values: list[float]) -> float | None:
    if len(t_min) < 2 or max(t_min) - min(t_min) <= 0:
        return None
    return float(np.polyfit(np.asarray(t_min) / 60, np.asarray(values), 1)[0])


def summarize(rows: list[dict[str, Any]], minutes: float, warmup_min: float) -> dict[str, Any]:
    """The soak's figures from its samples (rows with ``t_min``), after the warm-up."""
    post = [r for r in rows if r["t_min"] >= warmup_min - 1e-6] or rows[-2:]
    first, last = post[0], post[-1]
    k = max(1, min(3, len(post) // 3))  # growth: median of the last k against the first k

    def growth(key: str) -> int:
        return int(np.median([r[key] for r in post[-k:]]) - np.median([r[key] for r in post[:k]]))

    slope = _slope_per_h([r["t_min"] for r in post], [r["rss_mb"] for r in post])
    p99s = [float(r["period_ms_p99"]) for r in post if r.get("period_ms_p99") is not None]
    s: dict[str, Any] = {
        "bench": "soak",
        "minutes": minutes,
        "warmup_min": warmup_min,
        "samples_after_warmup": len(post),
        "rss_mb_first": rows[0]["rss_mb"],
        "rss_mb_after_warmup": first["rss_mb"],
        "rss_mb_last": last["rss_mb"],
        "rss_slope_mb_per_h": round(slope, 2) if slope is not None else None,
        "fd_growth": growth("fds"),
        "fds_after_warmup": first["fds"],
        "thread_growth": growth("threads"),
        "growth_window_samples": k,
        "threads_after_warmup": first["threads"],
        "db_growth_bytes": last["db_bytes"] - first["db_bytes"],
        "wal_bytes_max": max(r["wal_bytes"] for r in rows),
        "period_ms_p99_max": max(p99s) if p99s else None,
        "period_ms_p99_first": p99s[0] if p99s else None,
        "all_samples_quiet": all(r["quiet"] for r in rows),
    }
    ratio = (max(p99s) / p99s[0]) if p99s and p99s[0] else None
    s["period_p99_max_ratio_vs_first"] = round(ratio, 2) if ratio is not None else None
    s["targets"] = {
        "rss_slope_le_1_mb_per_h": slope is not None and slope <= TARGET_SLOPE_MB_PER_H,
        f"fd_growth_le_{FD_TOLERANCE}": s["fd_growth"] <= FD_TOLERANCE,
        f"thread_growth_le_{THREAD_TOLERANCE}": s["thread_growth"] <= THREAD_TOLERANCE,
        "period_p99_steady": ratio is not None and ratio <= P99_STEADY_RATIO,
    }
    return s


def run(*, quick: bool = False, argv: Sequence[str] = ()) -> Iterator[dict[str, Any]]:
    args = parse(argv, quick)
    for noisy in ("aioice", "aiortc", "httpx", "websockets"):
        logging.getLogger(noisy).setLevel(logging.WARNING)
    warmup = args.warmup_min if args.warmup_min is not None else min(5.0, args.minutes / 3)
    opts = ServerOptions(server_cmd=args.server_cmd, cwd=args.cwd,
                         pythonpath=args.server_pythonpath, time_scale=args.time_scale)  # fmt: skip
    rows: list[dict[str, Any]] = []
    tail: dict[str, Any] = {}
    with serve(opts) as srv:
        home(srv.url)
        out: queue.Queue[Any] = queue.Queue()
        worker = threading.Thread(target=lambda: asyncio.run(_soak(srv, args, out)), daemon=True)
        worker.start()
        deadline = time.monotonic() + args.minutes * 60 + 300
        while worker.is_alive() or not out.empty():
            try:
                item = out.get(timeout=1.0)
            except queue.Empty:
                if time.monotonic() > deadline:
                    raise RuntimeError("the soak did not finish") from None
                continue
            if "sample" in item:
                rows.append(item)
                yield item
            else:
                tail = item
    summary = summarize(rows, args.minutes, warmup)
    summary["churn"] = tail.get("churn")
    summary["churn_errors"] = tail.get("errors")
    summary["quick"] = quick
    yield summary
