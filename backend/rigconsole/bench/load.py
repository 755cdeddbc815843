"""``rigconsole bench load``: does the servo loop stay on time whatever the web side does?

``rigconsole serve`` runs as a subprocess on loopback ports (its code chosen by
``--server-cmd``/``--cwd``/``--server-pythonpath``) and is driven only from the outside.
After initialize + home through REST:

1. idle CPU: no client at all for a window; CPU of the server's whole process tree from /proc
   as a fraction of one core (``idle_cpu_frac``);
2. idle: only the samplers (``/api/health`` at 20 Hz, ``/api/state`` at 5 Hz);
3. loaded, all at once: 200 ``/ws/state`` clients (supervisor token), 50 REST clients polling
   ``/api/state``, 4 WebRTC viewers and 10 3D viewers (``/viz`` proxy) in a second process, a
   main scan (first half of the window; the arm is held still while it runs, so it is then
   cancelled) and plans alternating between two goals, executing (second half; planning
   continues through the first).

Per phase: the servo period p50/p99 (the state's ``loop`` window; the last sample of the phase)
and overruns (its counter's delta), the longest period (the state's ``tick_ms_max`` if it
reports one, else estimated from the gaps between the distinct ticks all clients saw), driver
timeouts (``device_fault`` events saying "no reply"/timeout; a ``drivers`` counter if the state
has one), ``/api/health`` latency p50/p99, server CPU. The last line is the summary with the
targets of issue 11 as booleans and how many clients connected and stayed connected.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import multiprocessing
import os
import queue
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rigconsole.bench import proctree
from rigconsole.bench.load_clients import (
    LOOP_MAX_KEYS,
    TIMEOUT_RE,
    Counters,
    TickSeen,
    driver_timeouts,
    health_sampler,
    last_event_id,
    motion_driver,
    rest_poller,
    state_sampler,
    state_ws_client,
)
from rigconsole.bench.served import SUPERVISOR, Served, ServerOptions, home, log_tail, serve
from rigconsole.bench.viewers import run_viewers

TARGETS = {"period_ms_p99": 12.0, "tick_ms_max": 30.0, "health_ms_p99": 50.0, "idle_cpu": 0.05}


def parse(argv: Sequence[str], quick: bool) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="rigconsole bench load")
    p.add_argument("--seconds", type=float, default=5.0 if quick else 30.0, help="per phase")
    p.add_argument("--server-cmd", default="", help="default: python -m rigconsole.cli serve")
    p.add_argument("--cwd", default=None, help="the server's working directory")
    p.add_argument("--server-pythonpath", default=None, help="the server's PYTHONPATH")
    p.add_argument("--time-scale", type=float, default=1.0)
    p.add_argument("--no-fast-homing", action="store_true", help="keep the 20 s homing")
    p.add_argument("--ws-clients", type=int, default=40 if quick else 200)
    p.add_argument("--rest-clients", type=int, default=10 if quick else 50)
    p.add_argument("--rest-hz", type=float, default=2.0, help="per REST client")
    p.add_argument("--video-viewers", type=int, default=1 if quick else 4)
    p.add_argument("--viz-viewers", type=int, default=2 if quick else 10)
    return p.parse_args(list(argv))


def _pct(values: list[float], q: float) -> float | None:
    return round(float(np.percentile(values, q)), 2) if values else None


def _loadavg() -> str:
    return " ".join(Path("/proc/loadavg").read_text().split()[:3])


def _counter_delta(first: Any, last: Any, word: str = "timeout") -> int | None:
    """Sum of the numeric fields whose name contains ``word``, last minus first (nested)."""

    def total(d: Any) -> int | None:
        if isinstance(d, dict):
            parts = [total(v) if not isinstance(v, int | float) or word not in k else int(v)
                     for k, v in d.items()]  # fmt: skip
            found = [x for x in parts if x is not None]
            return sum(found) if found else None
        if isinstance(d, list):
            found = [x for x in (total(v) for v in d) if x is not None]
            return sum(found) if found else None
        return None

    a, b = total(first), total(last)
    return None if a is None or b is None else b - a


def _loop_figures(samples: list[dict[str, Any]], seen: TickSeen) -> dict[str, Any]:
    if not samples:
        return {"loop_source": "no state sample"}
    first, last = samples[0]["loop"], samples[-1]["loop"]
    p99s = [float(s["loop"]["period_ms_p99"]) for s in samples if "period_ms_p99" in s["loop"]]
    out: dict[str, Any] = {
        "period_ms_p50": last.get("period_ms_p50"),
        "period_ms_p99": last.get("period_ms_p99"),
        "period_ms_p99_max_sample": max(p99s) if p99s else None,
        "compute_ms_p99": last.get("compute_ms_p99"),
        "overruns": (last["overruns"] - first["overruns"]) if "overruns" in last else None,
        "loop_source": "GET /api/state loop.period_ms_p50/p99 (the server's window, last "
        "sample of the phase), loop.overruns delta",
    }
    dt = samples[-1]["t"] - samples[0]["t"]
    if "tick" in last and dt > 0:
        out["tick_rate_hz"] = round((last["tick"] - first["tick"]) / dt, 1)
    reported = [k for k in LOOP_MAX_KEYS if k in last]
    if reported:
        out["tick_ms_max"] = max(float(s["loop"].get(reported[0], 0.0)) for s in samples)
        out["tick_ms_max_source"] = f"state loop.{reported[0]}"
    else:
        est = seen.max_period_ms(float(last.get("period_ms_p50") or 10.0))
        out["tick_ms_max"] = est["ms"]
        out["tick_ms_max_source"] = (
            f"estimate: largest gap between consecutive distinct (tick, t_s) seen by the "
            f"clients, other ticks at p50 ({est['ticks_seen']} ticks, "
            f"{est['adjacent_pairs']} adjacent pairs)"
        )
    out["drivers_timeouts_delta"] = _counter_delta(samples[0]["drivers"], samples[-1]["drivers"])
    return out


def _start_viewers(url: str, n_video: int, n_viz: int, window_s: float) -> tuple[Any, Any]:
    ctx = multiprocessing.get_context("spawn")
    out = ctx.Queue()
    proc = ctx.Process(target=run_viewers, args=(url, n_video, n_viz, window_s, out), daemon=True)
    proc.start()
    return proc, out


async def _phase(srv: Served, name: str, args: argparse.Namespace) -> dict[str, Any]:
    url, seconds, loaded = srv.url, args.seconds, name == "loaded"
    stop, c, seen = asyncio.Event(), Counters(), TickSeen()
    samples: list[dict[str, Any]] = []
    after, log0 = await last_event_id(url), srv.log_size()
    tasks = [asyncio.create_task(health_sampler(url, 20.0, stop, c))]
    viewers = None
    ramp_s = 0.0
    if loaded:
        ramp_s = 4.0 if args.seconds < 15 else 10.0
        if args.video_viewers or args.viz_viewers:
            viewers = _start_viewers(url, args.video_viewers, args.viz_viewers, ramp_s + seconds)
        gate = asyncio.Semaphore(16)
        tasks += [asyncio.create_task(state_ws_client(url, SUPERVISOR, stop, c, seen, gate))
                  for _ in range(args.ws_clients)]  # fmt: skip
        tasks += [asyncio.create_task(rest_poller(url, SUPERVISOR, args.rest_hz, stop, c))
                  for _ in range(args.rest_clients)]  # fmt: skip
        tasks.append(asyncio.create_task(motion_driver(url, ramp_s + seconds, stop, c)))
        await asyncio.sleep(ramp_s)  # connections ramp up; the scan starts
    c.window_t0 = time.monotonic()
    tasks.append(asyncio.create_task(state_sampler(url, 0.2, stop, samples, seen)))
    t0, cpu0, own0 = time.monotonic(), proctree.cpu_s(srv.pid), sum(os.times()[:2])
    await asyncio.sleep(seconds)
    span = time.monotonic() - t0
    cpu = proctree.cpu_s(srv.pid) - cpu0
    own = sum(os.times()[:2]) - own0
    stayed = c.ws_connected - c.ws_dropped
    stop.set()
    with contextlib.suppress(TimeoutError):
        await asyncio.wait_for(asyncio.gather(*tasks, return_exceptions=True), 40)
    faults = await driver_timeouts(url, after)
    log_lines = [x for x in srv.log_since(log0).splitlines() if TIMEOUT_RE.search(x)]
    row: dict[str, Any] = {
        "phase": name,
        "window_s": round(span, 1),
        **_loop_figures(samples, seen),
        "driver_timeouts": faults["timeouts"],
        "device_faults": faults["device_faults"],
        "driver_timeout_examples": faults["examples"],
        # the server logs a fault when a device goes from healthy to faulted (one event per
        # episode); its log may say more (a scan's reads), so count those lines too
        "driver_timeout_log_lines": len(log_lines),
        "driver_timeout_log_examples": [x[-160:] for x in log_lines[:3]],
        "health_ms_p50": _pct(c.health_ms, 50),
        "health_ms_p99": _pct(c.health_ms, 99),
        "health_ms_max": round(max(c.health_ms), 2) if c.health_ms else None,
        "health_samples": len(c.health_ms),
        "health_failed": c.health_failed,
        "health_skipped": c.health_skipped,
        "server_cpu_frac": round(cpu / span, 3),
        "server_pids": len(proctree.tree_pids(srv.pid)),
        "bench_cpu_frac": round(own / span, 3),  # the load generator's main process
        "loadavg": _loadavg(),
    }
    if loaded:
        row.update({
            "ws_state": {"requested": c.ws_requested, "connected": c.ws_connected,
                         "stayed": stayed, "msgs_per_s_per_client": round(
                             c.ws_messages / max(c.ws_connected, 1) / (span + ramp_s), 1),
                         "errors": sorted(set(c.ws_errors))[:3]},
            "rest": {"requested": c.rest_requested, "ok": c.rest_ok, "failed": c.rest_failed,
                     "clients_all_ok": c.rest_clients_ok},
            "motion": c.motion,
            "scan_running_samples": sum(s["scan"] == "running" for s in samples),
            "plan_executing_samples": sum(s["plan"] == "executing" for s in samples),
            "samples": len(samples),
        })  # fmt: skip
        row["viewers"] = _join_viewers(viewers)
    return row


def _join_viewers(viewers: tuple[Any, Any] | None) -> dict[str, Any]:
    if viewers is None:
        return {}
    proc, out = viewers
    try:
        result: dict[str, Any] = out.get(timeout=60)
    except queue.Empty:
        result = {"error": "the viewers process reported nothing"}
    proc.join(timeout=10)
    if proc.is_alive():
        proc.kill()
    return result


def _idle_cpu(srv: Served, seconds: float) -> dict[str, Any]:
    t0, cpu0 = time.monotonic(), proctree.cpu_s(srv.pid)
    time.sleep(seconds)
    span = time.monotonic() - t0
    frac = (proctree.cpu_s(srv.pid) - cpu0) / span
    return {"phase": "idle_cpu", "window_s": round(span, 1), "idle_cpu_frac": round(frac, 4),
            "server_pids": len(proctree.tree_pids(srv.pid)), "loadavg": _loadavg()}  # fmt: skip


def _summary(idle: dict[str, Any], loaded: dict[str, Any], cpu: dict[str, Any]) -> dict[str, Any]:
    def le(value: Any, limit: float) -> bool:
        return value is not None and float(value) <= limit

    s: dict[str, Any] = {
        "bench": "load",
        "period_ms_p50_idle": idle.get("period_ms_p50"),
        "period_ms_p99_idle": idle.get("period_ms_p99"),
        "tick_ms_max_idle": idle.get("tick_ms_max"),
        "period_ms_p50_loaded": loaded.get("period_ms_p50"),
        "period_ms_p99_loaded": loaded.get("period_ms_p99"),
        "tick_ms_max_loaded": loaded.get("tick_ms_max"),
        "tick_ms_max_source": loaded.get("tick_ms_max_source"),
        "overruns_idle": idle.get("overruns"),
        "overruns_loaded": loaded.get("overruns"),
        "tick_rate_hz_loaded": loaded.get("tick_rate_hz"),
        "driver_timeouts_idle": idle["driver_timeouts"],
        "driver_timeouts_loaded": loaded["driver_timeouts"],
        "driver_timeout_log_lines_loaded": loaded["driver_timeout_log_lines"],
        "health_ms_p99_idle": idle.get("health_ms_p99"),
        "health_ms_p50_loaded": loaded.get("health_ms_p50"),
        "health_ms_p99_loaded": loaded.get("health_ms_p99"),
        "health_skipped_loaded": loaded.get("health_skipped"),  # 40 still in flight: not sent
        "ws_state_msgs_per_s_per_client": loaded["ws_state"]["msgs_per_s_per_client"],  # of 30
        "idle_cpu_frac": cpu["idle_cpu_frac"],
        "server_cpu_frac_loaded": loaded.get("server_cpu_frac"),
    }
    p99i, p99l = s["period_ms_p99_idle"], s["period_ms_p99_loaded"]
    s["period_p99_ratio_loaded_vs_idle"] = round(p99l / p99i, 2) if p99i and p99l else None
    hi, hl = s["health_ms_p99_idle"], s["health_ms_p99_loaded"]
    s["health_p99_ratio_loaded_vs_idle"] = round(hl / hi, 2) if hi and hl else None
    s["targets"] = {
        "period_ms_p99_loaded_le_12": le(p99l, TARGETS["period_ms_p99"]),
        "tick_ms_max_loaded_le_30": le(s["tick_ms_max_loaded"], TARGETS["tick_ms_max"]),
        "driver_timeouts_loaded_0": s["driver_timeouts_loaded"] == 0
        and s["driver_timeout_log_lines_loaded"] == 0,
        "health_ms_p99_loaded_le_50": le(hl, TARGETS["health_ms_p99"]),
        "idle_cpu_frac_le_0_05": le(s["idle_cpu_frac"], TARGETS["idle_cpu"]),
    }
    v = loaded.get("viewers", {})
    s["clients"] = {
        "ws_state": {k: loaded["ws_state"][k] for k in ("requested", "connected", "stayed")},
        "rest": {"requested": loaded["rest"]["requested"],
                 "stayed": loaded["rest"]["clients_all_ok"]},
        "webrtc": {k: v.get(f"video_{k}") for k in ("requested", "connected", "stayed")},
        "viz": {k: v.get(f"viz_{k}") for k in ("requested", "connected", "stayed")},
    }  # fmt: skip
    s["motion"] = loaded.get("motion")
    return s


def run(*, quick: bool = False, argv: Sequence[str] = ()) -> Iterator[dict[str, Any]]:
    args = parse(argv, quick)
    for noisy in ("aioice", "aiortc", "httpx", "websockets"):  # per-request INFO lines
        logging.getLogger(noisy).setLevel(logging.WARNING)
    opts = ServerOptions(
        server_cmd=args.server_cmd, cwd=args.cwd, pythonpath=args.server_pythonpath,
        time_scale=args.time_scale, fast_homing=not args.no_fast_homing,
    )  # fmt: skip
    load0 = _loadavg()
    t_start = time.monotonic()
    with serve(opts) as srv:
        started_s = time.monotonic() - t_start
        try:
            home(srv.url)
        except RuntimeError:
            yield {"error": "homing failed", "server_log": log_tail(srv)}
            raise
        yield {"phase": "started", "startup_s": round(started_s, 1), "quick": quick,
               "server_pids": len(proctree.tree_pids(srv.pid)), "loadavg": load0}  # fmt: skip
        time.sleep(1.0 if quick else 3.0)  # homing's tail and the first map settle
        cpu = _idle_cpu(srv, args.seconds)
        yield cpu
        idle = asyncio.run(_phase(srv, "idle", args))
        yield idle
        loaded = asyncio.run(_phase(srv, "loaded", args))
        yield loaded
    summary = _summary(idle, loaded, cpu)
    summary.update({"quick": quick, "seconds_per_phase": args.seconds,
                    "loadavg_start": load0, "loadavg_end": _loadavg(),
                    "server_cmd": args.server_cmd or "python -m rigconsole.cli serve"})  # fmt: skip
    yield summary
