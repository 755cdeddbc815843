"""``rigconsole bench teleop``: command latency through /ws/teleop on loopback.

A WebSocket client (websockets, sync) sends joint commands at 60 Hz to a console on
127.0.0.1 running the simulated rig with its 100 Hz servo loop. A loop hook stamps the first
tick whose command carries each sequence number; latency = that tick - the send time (one
process, one perf_counter). Then the stop latency: at full speed the commands stop and the
watchdog (servo.command_timeout_s) plus the deceleration bring the setpoint to rest
(``stop_ms``); and with the deadman released instead (``release_stop_ms``). Medians quoted; the
machine is shared and noisy.
"""

from __future__ import annotations

import contextlib
import json
import math
import secrets
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from rigconsole.bench.live import free_port, live_server
from rigconsole.control.loop import LoopSnapshot
from rigconsole.settings import Settings

COMMAND_HZ = 60.0


class _Stamps:
    """Loop-thread hook: when each command seq first reaches a tick, and when the arm rests."""

    def __init__(self) -> None:
        self.first_tick_s: dict[int, float] = {}
        self.rest_after_s: float | None = None
        self.watch_rest = False

    def __call__(self, snap: LoopSnapshot) -> None:
        now = time.perf_counter()
        seq = snap.command_seq
        if seq is not None and seq not in self.first_tick_s:
            self.first_tick_s[seq] = now
        if self.watch_rest and self.rest_after_s is None and not np.any(snap.setpoint_qd_rad_s):
            self.rest_after_s = now


class _Client:
    def __init__(self, url: str, token: str) -> None:
        from websockets.sync.client import connect

        auth = {"Authorization": f"Bearer {token}"}
        self.ws = connect(url, max_size=2**22, additional_headers=auth)
        self.welcome = json.loads(self.ws.recv())
        self.seq = 0
        self.sent_s: dict[int, float] = {}
        self.rtts_ms: list[float] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        with contextlib.suppress(Exception):
            for raw in self.ws:
                msg = json.loads(raw)
                if msg["type"] == "pong":
                    self.rtts_ms.append(time.perf_counter() * 1000 - msg["t_client_ms"])

    def send(self, kind: str, **fields: Any) -> int:
        self.seq += 1
        t = time.perf_counter()
        msg = {"v": 1, "type": kind, "seq": self.seq, "t_client_ms": t * 1000, **fields}
        self.sent_s[self.seq] = t
        self.ws.send(json.dumps(msg))
        return self.seq

    def command(self, axes: list[float], deadman: bool = True) -> int:
        return self.send("command", deadman=deadman, mode="joint", axes=axes)

    def close(self) -> None:
        self.ws.close()


def _stream(client: _Client, duration_s: float, axes_at: Any) -> list[int]:
    period = 1.0 / COMMAND_HZ
    t0 = time.perf_counter()
    next_t = t0
    seqs = []
    while (now := time.perf_counter()) - t0 < duration_s:
        seqs.append(client.command(axes_at(now - t0)))
        if len(seqs) % 6 == 0:
            client.send("ping")
        next_t += period
        time.sleep(max(0.0, next_t - time.perf_counter()))
    return seqs


def _pct(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else math.nan


class _Poller:
    """The servo loop runs in the core process (core/): read its published snapshot ~1 kHz
    and feed the stamps (adds at most ~1 ms to each figure)."""

    def __init__(self, rig: Any, stamps: _Stamps) -> None:
        self.rig, self.stamps, self.running = rig, stamps, True
        self.thread = threading.Thread(target=self._run, name="bench-poll", daemon=True)
        self.thread.start()

    def _run(self) -> None:
        last_t = None
        while self.running:
            snap = self.rig.state().loop
            if snap.t_s != last_t:
                last_t = snap.t_s
                self.stamps(snap)
            time.sleep(0.001)

    def stop(self) -> None:
        self.running = False
        self.thread.join(timeout=2)


def _home(http: Any) -> None:
    """Initialize and home over REST, as an operator would."""
    for step in ("initialize", "home"):
        r = http.post(f"/api/robot/{step}")
        if r.status_code != 202:
            raise RuntimeError(f"{step}: {r.status_code} {r.text}")
        deadline = time.monotonic() + 60
        while True:
            robot = http.get("/api/state").json()["robot"]
            if robot["busy"] is None and (step != "home" or robot["homed"]):
                break
            if time.monotonic() > deadline:
                raise RuntimeError(f"{step} did not finish")
            time.sleep(0.05)


def _stop_trial(client: _Client, stamps: _Stamps, sign: float, *, release: bool) -> float:
    _stream(client, 0.5, lambda _t: [sign, 0, 0, 0, 0])  # full speed on the base
    stamps.rest_after_s, stamps.watch_rest = None, True
    if release:
        client.command([0, 0, 0, 0, 0], deadman=False)
    t_last = client.sent_s[client.seq]
    deadline = time.perf_counter() + 2.0
    while stamps.rest_after_s is None and time.perf_counter() < deadline:
        time.sleep(0.002)
    stamps.watch_rest = False
    rest = stamps.rest_after_s
    time.sleep(0.2)
    return math.nan if rest is None else (rest - t_last) * 1000


def _settings() -> Settings:
    tmp = Path(tempfile.mkdtemp(prefix="rigconsole-bench-"))
    return Settings(
        operator_token=secrets.token_urlsafe(18),
        supervisor_token=secrets.token_urlsafe(18),
        port=free_port(),
        viser_port=0,
        db_path=str(tmp / "events.db"),
        time_scale=5.0,  # real-ish time for the arm; homing then takes 4 s
        video=False,
        viz=False,
    )


def _prepare(rig: Any, http: Any) -> None:
    """Homed, full speed, and a scanned map far away (a wall 2 m off): the guard stays on,
    and with a map it allows full speed (without one it caps at no_map_speed_fraction)."""
    _home(http)
    ys, zs = np.meshgrid(np.linspace(-2, 2, 41), np.linspace(0, 1.5, 16))
    wall_m = np.column_stack([np.full(ys.size, 2.0), ys.ravel(), zs.ravel()])
    rig.set_map(wall_m, map_id="bench-far-wall", wait=True)
    http.put("/api/robot/speed", json={"level": len(rig.cfg.servo.speed_levels) - 1})


def _latency(client: _Client, stamps: _Stamps, rig: Any, duration_s: float) -> dict[str, Any]:
    seqs = _stream(client, duration_s, lambda t: [0.5 if (t % 2.0) < 1.0 else -0.5, 0, 0, 0, 0])
    time.sleep(0.2)
    lat = [
        (stamps.first_tick_s[s] - client.sent_s[s]) * 1000 for s in seqs if s in stamps.first_tick_s
    ]
    loop_stats = _loop_stats(rig)
    return {
        "phase": "latency",
        "commands": len(seqs),
        "reached_a_tick": len(lat),  # the rest were superseded within one tick
        "command_hz": COMMAND_HZ,
        "loop_hz": rig.cfg.servo.rate_hz,
        "latency_ms_p50": _pct(lat, 50),
        "latency_ms_p99": _pct(lat, 99),
        "latency_ms_max": max(lat) if lat else math.nan,
        "ws_rtt_ms_p50": _pct(client.rtts_ms, 50),
        "ws_rtt_ms_p99": _pct(client.rtts_ms, 99),
        "loop_period_ms_p50": loop_stats["period_ms_p50"],
        "loop_period_ms_p99": loop_stats["period_ms_p99"],
    }


def _loop_stats(rig: Any) -> dict[str, float]:
    from rigconsole.api.state import build_state

    loop = build_state(rig).loop
    return {
        "period_ms_p50": loop.period_ms_p50 or math.nan,
        "period_ms_p99": loop.period_ms_p99 or math.nan,
    }


def run(*, quick: bool = False) -> Iterator[dict[str, Any]]:
    settings = _settings()
    with live_server(settings) as (base_url, app):
        host = base_url.removeprefix("http://")
        import httpx

        rig = app.state.rig
        auth = {"Authorization": f"Bearer {settings.operator_token}"}
        http = httpx.Client(base_url=base_url, headers=auth, timeout=10)
        _prepare(rig, http)
        stamps = _Stamps()
        poller = _Poller(rig, stamps)
        client = _Client(f"ws://{host}/ws/teleop?label=bench", settings.operator_token)
        try:
            row = _latency(client, stamps, rig, 3.0 if quick else 10.0)
            yield row
            trials = 3 if quick else 7
            stops = [_stop_trial(client, stamps, (-1) ** i, release=False) for i in range(trials)]
            yield {"phase": "watchdog_stop", "stop_ms": stops}
            releases = [_stop_trial(client, stamps, (-1) ** i, release=True) for i in range(trials)]
            yield {"phase": "release_stop", "release_stop_ms": releases}
        finally:
            client.close()
            poller.stop()
        from rigconsole.bench.impair import Impairment
        from rigconsole.bench.teleop_impaired import impaired_case

        time.sleep(0.5)  # the first connection's lease is released
        imp = impaired_case(rig, host, settings.operator_token, Impairment(), quick=quick)
        yield imp
        timeout_ms = float(rig.cfg.servo.command_timeout_s * 1000)
    p50 = row["latency_ms_p50"]
    yield {
        "bench": "teleop",
        "latency_ms_p50": p50,
        "latency_ms_p99": row["latency_ms_p99"],
        "stop_ms": _pct(stops, 50),
        "stop_ms_max": max(stops),
        "release_stop_ms": _pct(releases, 50),
        "watchdog_timeout_ms": timeout_ms,
        # ratios within this run: latency against one loop period and against a WS round trip
        "latency_p50_over_loop_period": p50 / row["loop_period_ms_p50"],
        "latency_p50_over_ws_rtt_p50": p50 / row["ws_rtt_ms_p50"],
        "stop_over_release_stop": _pct(stops, 50) / _pct(releases, 50),
        # 150 ms RTT, 30 ms jitter, 2 % loss (bench/impair.py); stop from the last received
        "impaired.latency_ms_p50": imp["latency_ms_p50"],
        "impaired.latency_ms_p99": imp["latency_ms_p99"],
        "impaired.stop_ms": _pct(imp["stop_ms_after_last_received"], 50),
        "impaired.stop_ms_max": max(imp["stop_ms_after_last_received"]),
        "impaired.applied_out_of_order": imp["applied_out_of_order"],
        "impaired.stop_within_250ms": max(imp["stop_ms_after_last_received"]) <= 250.0,
        "quick": quick,
    }
