"""The load bench's clients, all on one asyncio loop: /ws/state readers, REST pollers, the
/api/health and /api/state samplers, and the motion driver (a main scan, then plans executing).

Everything reads the console from the outside; the state's keys are read where they exist and
their source is recorded, so the same client code measures today's server and a rebuilt one.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import re
import time
from dataclasses import dataclass, field
from typing import Any

import httpx

from rigconsole.bench.served import OPERATOR, auth, ws_connect

# the state's loop block as starlette's send_json writes it: "tick":N,"t_s":X
_TICK_RE = re.compile(rb'"tick":\s*(\d+),\s*"t_s":\s*([-+0-9.eE]+)')
# a driver that waited in vain: "no reply to 'PP' within 0.5 s", "no prompt within 0.5 s after"
TIMEOUT_RE = re.compile(r"no (reply|prompt|answer)|time[d ]?out|within [0-9.]+ ?s", re.I)
LOOP_MAX_KEYS = ("tick_ms_max", "period_ms_max")
# two reachable goals near each other: the scan pose and the same with the base turned
GOALS: tuple[dict[str, Any], ...] = (
    {"pose": "scan"},
    {"q_rad": [0.35, -1.047198, 1.047198, -0.785398, 0.0]},
)


@dataclass
class TickSeen:
    """Distinct (tick, t_s) pairs seen in state messages: the gaps between consecutive ticks
    estimate the longest servo period when the server does not report it."""

    pairs: dict[int, float] = field(default_factory=dict)

    def add_text(self, data: bytes) -> None:
        m = _TICK_RE.search(data)
        if m is not None:
            self.pairs.setdefault(int(m.group(1)), float(m.group(2)))

    def add(self, loop: dict[str, Any]) -> None:
        if "tick" in loop and "t_s" in loop:
            self.pairs.setdefault(int(loop["tick"]), float(loop["t_s"]))

    def max_period_ms(self, p50_ms: float) -> dict[str, Any]:
        """The largest gap, the other ticks in it taken at the median period."""
        ticks = sorted(self.pairs)
        best, adjacent = 0.0, 0
        for a, b in itertools.pairwise(ticks):
            k = b - a
            adjacent += k == 1
            gap_ms = (self.pairs[b] - self.pairs[a]) * 1000 - (k - 1) * p50_ms
            best = max(best, gap_ms)
        return {"ms": round(best, 2), "ticks_seen": len(ticks), "adjacent_pairs": adjacent}


@dataclass
class Counters:
    ws_requested: int = 0
    ws_connected: int = 0
    ws_dropped: int = 0
    ws_messages: int = 0
    ws_errors: list[str] = field(default_factory=list)
    rest_requested: int = 0
    rest_ok: int = 0
    rest_failed: int = 0
    rest_clients_ok: int = 0  # clients whose every request succeeded
    health_ms: list[float] = field(default_factory=list)
    health_failed: int = 0
    health_skipped: int = 0  # not sent: max_in_flight requests were still waiting
    window_t0: float = float("inf")  # measurement window start (monotonic)
    motion: dict[str, int] = field(default_factory=dict)

    def bump(self, key: str) -> None:
        self.motion[key] = self.motion.get(key, 0) + 1


async def state_ws_client(
    url: str, token: str, stop: asyncio.Event, c: Counters, seen: TickSeen, gate: asyncio.Semaphore
) -> None:
    c.ws_requested += 1
    try:
        async with gate:
            ws = await ws_connect(f"ws://{url.removeprefix('http://')}/ws/state", token,
                                  open_timeout=30, max_size=2**22, compression=None)  # fmt: skip
    except Exception as exc:
        c.ws_errors.append(f"{type(exc).__name__}: {exc}"[:160])
        return
    c.ws_connected += 1
    try:
        while not stop.is_set():
            try:
                msg = await asyncio.wait_for(ws.recv(decode=False), timeout=0.5)
            except TimeoutError:
                continue
            c.ws_messages += 1
            seen.add_text(msg)
    except Exception:
        c.ws_dropped += 1
    finally:
        with contextlib.suppress(Exception):
            await ws.close()


async def rest_poller(url: str, token: str, hz: float, stop: asyncio.Event, c: Counters) -> None:
    c.rest_requested += 1
    failed = 0
    async with httpx.AsyncClient(base_url=url, headers=auth(token), timeout=10) as http:
        next_t = time.monotonic()
        while not stop.is_set():
            try:
                r = await http.get("/api/state")
                ok = r.status_code == 200
            except httpx.HTTPError:
                ok = False
            c.rest_ok += ok
            c.rest_failed += not ok
            failed += not ok
            next_t += 1.0 / hz
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(stop.wait(), max(0.0, next_t - time.monotonic()))
    c.rest_clients_ok += failed == 0


async def health_sampler(
    url: str, hz: float, stop: asyncio.Event, c: Counters, max_in_flight: int = 40
) -> None:
    """``GET /api/health`` sent every 1/hz s whether or not the last one has answered (a slow
    answer must not hide the requests it delays); latency in ms, counted for requests sent
    after ``c.window_t0``."""
    limits = httpx.Limits(max_connections=max_in_flight, max_keepalive_connections=max_in_flight)
    async with httpx.AsyncClient(base_url=url, timeout=30, limits=limits) as http:
        in_flight: set[asyncio.Task[None]] = set()

        async def one() -> None:
            t_sent, t0 = time.monotonic(), time.perf_counter()
            try:
                ok = (await http.get("/api/health")).status_code == 200
            except httpx.HTTPError:
                ok = False
            if t_sent < c.window_t0:
                return
            if ok:
                c.health_ms.append((time.perf_counter() - t0) * 1000)
            else:
                c.health_failed += 1

        next_t = time.monotonic()
        while not stop.is_set():
            if len(in_flight) < max_in_flight:
                task = asyncio.create_task(one())
                in_flight.add(task)
                task.add_done_callback(in_flight.discard)
            elif time.monotonic() >= c.window_t0:
                c.health_skipped += 1
            next_t = max(next_t + 1.0 / hz, time.monotonic() - 1.0)
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(stop.wait(), max(0.0, next_t - time.monotonic()))
        if in_flight:
            await asyncio.wait(in_flight, timeout=30)


async def state_sampler(
    url: str, period_s: float, stop: asyncio.Event, out: list[dict[str, Any]], seen: TickSeen
) -> None:
    """``GET /api/state`` every ``period_s``: the loop block, driver counters, scan and plan."""
    async with httpx.AsyncClient(base_url=url, headers=auth(OPERATOR), timeout=10) as http:
        while not stop.is_set():
            with contextlib.suppress(httpx.HTTPError, ValueError):
                state = (await http.get("/api/state")).json()
                loop = dict(state.get("loop") or {})
                seen.add(loop)
                out.append({
                    "t": time.monotonic(),
                    "loop": loop,
                    "drivers": state.get("drivers"),
                    "scan": (state.get("scan") or {}).get("status"),
                    "plan": (state.get("plan") or {}).get("status"),
                })  # fmt: skip
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(stop.wait(), period_s)


async def _wait_status(http: httpx.AsyncClient, key: str, stop: asyncio.Event, until: float) -> str:
    """Poll the state until its ``key`` (scan or plan) stops running, or ``until``."""
    while not stop.is_set() and time.monotonic() < until:
        with contextlib.suppress(httpx.HTTPError, ValueError):
            status = ((await http.get("/api/state")).json().get(key) or {}).get("status")
            if status not in ("running", "executing", "planning", "pending"):
                return str(status)
        await asyncio.sleep(0.25)
    return "window_ended"


async def motion_driver(url: str, window_s: float, stop: asyncio.Event, c: Counters) -> None:
    """The arm is held still while a scan runs, so a scan and a plan cannot execute at once:
    a main scan runs through the first half of the window (then is cancelled) while the
    planner keeps planning; in the second half plans alternate between two goals, executing."""
    t0 = time.monotonic()
    half = t0 + window_s / 2
    async with httpx.AsyncClient(base_url=url, headers=auth(OPERATOR), timeout=30) as http:
        r = await http.post("/api/scans", json={"kind": "main"})
        c.bump(f"scan_start_{r.status_code}")
        scan_id = r.json().get("id") if r.status_code == 202 else None
        i = 0
        while not stop.is_set():
            scanning = time.monotonic() < half and scan_id is not None
            if not scanning and scan_id is not None:
                r = await http.post(f"/api/scans/{scan_id}/cancel")
                c.bump(f"scan_cancel_{r.status_code}")
                await _wait_status(http, "scan", stop, time.monotonic() + 10)
                scan_id = None
            r = await http.post("/api/plans", json=GOALS[i % len(GOALS)])
            c.bump(f"plan_{r.status_code}")
            if r.status_code != 201:
                await asyncio.sleep(0.5)
                i += 1
                continue
            if scanning:  # planned, but the arm is held for the scan
                i += 1
                await asyncio.sleep(0.5)
                continue
            r = await http.post(f"/api/plans/{r.json()['id']}/execute")
            c.bump(f"execute_{r.status_code}")
            if r.status_code == 202:
                status = await _wait_status(http, "plan", stop, t0 + window_s + 30)
                c.bump(f"plan_ended_{status}")
                i += 1
            else:
                await asyncio.sleep(0.5)
        if scan_id is not None:
            with contextlib.suppress(httpx.HTTPError):
                await http.post(f"/api/scans/{scan_id}/cancel")


async def driver_timeouts(url: str, after_id: int) -> dict[str, Any]:
    """``device_fault`` events after ``after_id`` whose message says the driver waited in vain
    (no reply / no prompt within its timeout)."""
    timeouts: list[str] = []
    faults = 0
    last = after_id
    async with httpx.AsyncClient(base_url=url, headers=auth(OPERATOR), timeout=20) as http:
        while True:
            page = (await http.get("/api/events", params={"after_id": last, "limit": 1000})).json()
            for e in page["events"]:
                if e.get("kind") != "device_fault":
                    continue
                faults += 1
                msg = str(e.get("message", ""))
                if TIMEOUT_RE.search(msg):
                    timeouts.append(msg[:120])
            if not page["events"]:
                break
            last = page["next_after_id"]
    return {"device_faults": faults, "timeouts": len(timeouts), "examples": timeouts[:3],
            "last_event_id": last}  # fmt: skip


async def last_event_id(url: str) -> int:
    async with httpx.AsyncClient(base_url=url, headers=auth(OPERATOR), timeout=20) as http:
        last = 0
        while True:
            page = (await http.get("/api/events", params={"after_id": last, "limit": 1000})).json()
            if not page["events"]:
                return last
            last = int(page["next_after_id"])
