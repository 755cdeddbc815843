"""``rigconsole bench viz``: what the live 3D view costs.

1. First scene: a protocol-level viewer connects through the console's ``/viz`` proxy (and,
   for the ratio, straight to viser) and reads until viser's end-of-replay marker, with a map
   of 1e4, 1e5 and 1e6 points. Median of several connections.
2. Bytes per second per viewer while the arm swings its base (3 viewers, after the replay).
3. The servo loop's tick p99 (compute time and period) with 0, 3 and 10 viewers connected while
   the arm moves; the viewers run in another process so their decoding does not share the
   console's GIL (a browser would not either).

Everything runs on loopback in one console process on the simulated rig, in real time (a
faster simulated clock makes the simulated arm integrate more sub-steps per servo tick, which
would distort the tick figures); homing therefore takes the arm's real 20 s.
"""

from __future__ import annotations

import asyncio
import multiprocessing
import secrets
import statistics
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from rigconsole.bench.live import free_port
from rigconsole.bench.viz_client import first_scene_s, run_viewers
from rigconsole.control.commands import Mode

SIZES = (10_000, 100_000, 1_000_000)


class _Console:
    """The console app under uvicorn on 127.0.0.1 in a thread."""

    def __init__(self, tmp: Path) -> None:
        import uvicorn

        from rigconsole.app import create_app
        from rigconsole.settings import Settings

        self.token = secrets.token_urlsafe(24)
        self.port = free_port()
        settings = Settings(
            operator_token=secrets.token_urlsafe(24), supervisor_token=self.token,
            db_path=str(tmp / "bench.db"), time_scale=1.0, port=self.port, viser_port=0,
        )  # fmt: skip
        self.app = create_app(settings)
        config = uvicorn.Config(self.app, host="127.0.0.1", port=self.port, log_level="warning")
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, daemon=True)

    def __enter__(self) -> _Console:
        self.thread.start()
        deadline = time.monotonic() + 60
        while not self.server.started:
            if time.monotonic() > deadline:
                raise RuntimeError("console did not start")
            time.sleep(0.05)
        return self

    def __exit__(self, *exc: object) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=15)

    @property
    def rig(self) -> Any:
        return self.app.state.rig

    @property
    def viz(self) -> Any:
        return self.app.state.viz

    def proxy_url(self) -> str:
        return f"ws://127.0.0.1:{self.port}/viz"

    def proxy_headers(self) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.token}"}

    def direct_url(self) -> str:
        return f"ws://127.0.0.1:{self.viz.port}"


def _wait(predicate: Any, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise RuntimeError("timed out")
        time.sleep(0.02)


def _home(rig: Any) -> None:
    rig.initialize("bench")
    _wait(lambda: rig.devices.arm.initialized and rig.operation is None)
    rig.home("bench")
    _wait(lambda: rig.devices.arm.homed and rig.operation is None)


def _set_map(c: _Console, n: int) -> None:
    rng = np.random.default_rng(n)
    pts = rng.uniform([0.5, -0.6, 0.0], [0.9, 0.6, 0.9], (n, 3))  # away from the folded arm
    world = c.rig.world.rebuild(pts, map_id=f"bench-{n}")
    _wait(lambda: c.viz.cloud.version == world.version)  # set once the cloud is queued
    time.sleep(0.2)


def _first_scene(c: _Console, n: int, repeats: int) -> dict[str, Any]:
    _set_map(c, n)
    out: dict[str, Any] = {"case": "first_scene", "points": n}
    routes = (("proxy", c.proxy_url(), c.proxy_headers()), ("direct", c.direct_url(), None))
    for route, url, headers in routes:
        times, sizes = [], []
        for _ in range(repeats):
            s, size, has_cloud = asyncio.run(first_scene_s(url, headers=headers))
            if not has_cloud:
                raise RuntimeError("the replay held no point cloud")
            times.append(s * 1000)
            sizes.append(size)
        out[f"{route}_ms_median"] = statistics.median(times)
        out[f"{route}_ms_min"] = min(times)
        out["bytes"] = int(statistics.median(sizes))
    out["proxy_over_direct"] = out["proxy_ms_median"] / out["direct_ms_median"]
    return out


class _Swing:
    """Swings the base back and forth through the REST-equivalent jog, until stopped."""

    def __init__(self, rig: Any) -> None:
        self.rig = rig
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        t0 = time.monotonic()
        while not self.stop.wait(0.1):
            v = 0.8 if int((time.monotonic() - t0) / 1.5) % 2 == 0 else -0.8
            self.rig.jog(Mode.JOINT, (v, 0.0, 0.0, 0.0, 0.0), 0.3)

    def __enter__(self) -> _Swing:
        self.rig.loop.set_speed_level(2)
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join()
        self.rig.stop("bench")


def _motion_phase(c: _Console, viewers: int, settle_s: float, window_s: float) -> dict[str, Any]:
    ctx = multiprocessing.get_context("spawn")
    queue = ctx.Queue()
    proc = None
    if viewers:
        args = (c.proxy_url(), c.proxy_headers(), viewers, settle_s, window_s, queue)
        proc = ctx.Process(target=run_viewers, args=args, daemon=True)
        proc.start()
    time.sleep(settle_s + 0.5)  # the child starts (spawn) and replays; then measure
    stats = c.rig.loop.stats
    stats.compute_s.clear()
    stats.periods_s.clear()
    q_prev, travel = c.rig.snapshot().measured_q_rad.copy(), 0.0
    end = time.monotonic() + window_s - 1.0
    while time.monotonic() < end:  # the base's travel: the arm really moved meanwhile
        time.sleep(0.05)
        q = c.rig.snapshot().measured_q_rad.copy()
        travel, q_prev = travel + float(abs(q[0] - q_prev[0])), q
    summary = stats.summary()
    per_viewer: list[dict[str, Any]] = []
    if proc is not None:
        per_viewer = queue.get(timeout=window_s + 60)
        proc.join(timeout=10)
    rates = [v["bytes_per_s"] for v in per_viewer]
    return {
        "case": "motion", "viewers": viewers, "base_travel_rad": travel,
        "servo_compute_ms_p50": summary["compute_ms_p50"],
        "servo_compute_ms_p99": summary["compute_ms_p99"],
        "servo_period_ms_p99": summary["period_ms_p99"],
        "bytes_per_s_per_viewer_median": statistics.median(rates) if rates else 0.0,
        "viewers_replayed": sum(1 for v in per_viewer if v["replayed"]),
        "viz_step_ms_p99": c.viz.stats()["step_ms_p99"],
    }  # fmt: skip


def _median(rows: list[dict[str, Any]], key: str) -> float:
    return float(statistics.median(r[key] for r in rows))


def run(*, quick: bool = False) -> Iterator[dict[str, Any]]:
    repeats = 3 if quick else 9
    rounds = 1 if quick else 3
    settle_s, window_s = (4.0, 4.0) if quick else (5.0, 8.0)
    sizes = SIZES[:2] if quick else SIZES
    cases = (("viz_paused", 0), ("viewers", 0), ("viewers", 3), ("viewers", 10))
    with tempfile.TemporaryDirectory() as tmp, _Console(Path(tmp)) as c:
        _home(c.rig)
        first: dict[int, dict[str, Any]] = {}
        for n in sizes:
            first[n] = _first_scene(c, n, repeats)
            yield first[n]
        _set_map(c, 10_000)
        phases: dict[tuple[str, int], list[dict[str, Any]]] = {k: [] for k in cases}
        with _Swing(c.rig):
            for r in range(rounds):  # interleaved: the shared machine's load drifts
                for case in cases:
                    c.viz.pause(case[0] == "viz_paused")
                    row = _motion_phase(c, case[1], settle_s, window_s)
                    row.update({"round": r, "viz": "paused" if case[0] == "viz_paused" else "on"})
                    phases[case].append(row)
                    yield row
            c.viz.pause(False)
    tick = {k: _median(v, "servo_compute_ms_p99") for k, v in phases.items()}
    period = {k: _median(v, "servo_period_ms_p99") for k, v in phases.items()}
    p0, p10 = tick[("viewers", 0)], tick[("viewers", 10)]
    yield {
        "bench": "viz",
        "quick": quick,
        "first_scene_ms_1e4": first[10_000]["proxy_ms_median"],
        "first_scene_ms_1e5": first[100_000]["proxy_ms_median"],
        "first_scene_ms_1e6": first[1_000_000]["proxy_ms_median"] if not quick else None,
        "first_scene_direct_ms_1e5": first[100_000]["direct_ms_median"],
        "bytes_per_s_per_viewer": _median(phases[("viewers", 3)], "bytes_per_s_per_viewer_median"),
        "bytes_per_s_per_viewer_10": _median(
            phases[("viewers", 10)], "bytes_per_s_per_viewer_median"
        ),
        "servo_tick_p99_ms_viz_paused": tick[("viz_paused", 0)],
        "servo_tick_p99_ms_0_viewers": p0,
        "servo_tick_p99_ms_3_viewers": tick[("viewers", 3)],
        "servo_tick_p99_ms_10_viewers": p10,
        "servo_tick_p99_ratio_10_over_0": p10 / p0 if p0 else None,
        "servo_tick_p99_ratio_0_over_paused": p0 / tick[("viz_paused", 0)],
        "servo_period_p99_ms_0_viewers": period[("viewers", 0)],
        "servo_period_p99_ms_10_viewers": period[("viewers", 10)],
        "rounds": rounds,
        "note": "medians over rounds; tick = servo compute time per tick (p99 over each "
        "window); viewers connect through the /viz proxy from another process",
    }
