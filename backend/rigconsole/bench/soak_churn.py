"""The soak's churn, on one asyncio loop against a ``rigconsole serve`` subprocess: video
viewers joining and leaving, 3D viewers coming and going, and an operator cycle (a teleop
session whose lease passes between two operator connections, a scan, a plan executed, a map
imported, old scans deleted).

Every churn loop passes the ``Gate`` before it starts a client and holds it while the client is
connected, so the sampler can quiesce the churn and read RSS, fds and threads at a moment with
no client connected: counts taken at comparable moments, whatever was in flight.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import random
import time
from collections.abc import AsyncIterator
from dataclasses import dataclass, field
from typing import Any

import httpx
import numpy as np

from rigconsole.bench.load_clients import GOALS
from rigconsole.bench.served import OPERATOR, SUPERVISOR, auth, ws_connect
from rigconsole.bench.viewers import VizViewer, viz_viewer

SCANS = (
    {"kind": "local", "half_width_pan_rad": 0.07, "half_width_tilt_rad": 0.035},
    {"kind": "main", "pan_min_rad": -0.3, "pan_max_rad": 0.3, "tilt_min_rad": -0.3,
     "tilt_max_rad": -0.16, "tilt_step_rad": 0.07},
)  # fmt: skip
KEEP_SCANS = 4


@dataclass
class Gate:
    """Open: churn may start clients. ``quiesce`` closes it and waits for the active ones."""

    open: asyncio.Event = field(default_factory=asyncio.Event)
    active: int = 0

    def __post_init__(self) -> None:
        self.open.set()

    @contextlib.asynccontextmanager
    async def client(self) -> AsyncIterator[None]:
        await self.open.wait()
        self.active += 1
        try:
            yield
        finally:
            self.active -= 1

    async def quiesce(self, timeout_s: float) -> bool:
        self.open.clear()
        deadline = time.monotonic() + timeout_s
        while self.active and time.monotonic() < deadline:
            await asyncio.sleep(0.1)
        return self.active == 0


@dataclass
class Churn:
    counts: dict[str, int] = field(default_factory=dict)
    errors: dict[str, str] = field(default_factory=dict)

    def bump(self, key: str) -> None:
        self.counts[key] = self.counts.get(key, 0) + 1

    def fail(self, key: str, exc: BaseException) -> None:
        self.bump(f"{key}_failed")
        self.errors[key] = f"{type(exc).__name__}: {exc}"[:200]


async def _pause(stop: asyncio.Event, seconds: float) -> None:
    with contextlib.suppress(TimeoutError):
        await asyncio.wait_for(stop.wait(), seconds)


async def video_churn(url: str, gate: Gate, stop: asyncio.Event, c: Churn, seed: int) -> None:
    """A viewer joins, watches 2-5 s, leaves; again after 1-3 s."""
    from rigconsole.video.receiver import StereoReceiver

    rnd = random.Random(seed)
    while not stop.is_set():
        async with gate.client():
            rx = StereoReceiver(url, SUPERVISOR, decode=False)
            try:
                await rx.start()
                await _pause(stop, rnd.uniform(2.0, 5.0))
                frames = sum(s.frames for s in rx.sinks)
                c.bump("video_sessions" if frames else "video_no_frames")
            except Exception as exc:
                c.fail("video", exc)
            finally:
                with contextlib.suppress(Exception):
                    await rx.close()
        await _pause(stop, rnd.uniform(1.0, 3.0))


async def viz_churn(url: str, gate: Gate, stop: asyncio.Event, c: Churn, seed: int) -> None:
    """A 3D viewer connects through /viz, stays 2-5 s, leaves; again after 1-3 s."""
    rnd = random.Random(seed)
    ws_url = f"ws://{url.removeprefix('http://')}/viz"
    while not stop.is_set():
        async with gate.client():
            viewer, leave = VizViewer(), asyncio.Event()
            task = asyncio.create_task(viz_viewer(ws_url, viewer, leave, SUPERVISOR))
            await _pause(stop, rnd.uniform(2.0, 5.0))
            leave.set()
            await task
            c.bump("viz_sessions" if viewer.replayed else "viz_no_scene")
            if viewer.error and not viewer.replayed:
                c.errors["viz"] = viewer.error
        await _pause(stop, rnd.uniform(1.0, 3.0))


class _Teleop:
    """One /ws/teleop connection with a reader task that keeps the newest lease view."""

    def __init__(self, ws: Any) -> None:
        self.ws = ws
        self.seq = 0
        self.you_hold = False
        self.reader = asyncio.create_task(self._read())

    @classmethod
    async def open(cls, url: str, label: str) -> _Teleop:
        host = url.removeprefix("http://")
        ws = await ws_connect(f"ws://{host}/ws/teleop?label={label}", OPERATOR, open_timeout=15)
        self = cls(ws)
        return self

    async def _read(self) -> None:
        with contextlib.suppress(Exception):
            async for raw in self.ws:
                msg = json.loads(raw)
                if msg.get("type") == "welcome":
                    self.you_hold = bool(msg.get("you_hold"))
                elif msg.get("type") == "state":
                    self.you_hold = bool((msg.get("lease") or {}).get("you_hold", self.you_hold))

    async def send(self, kind: str, **fields: Any) -> None:
        self.seq += 1
        msg = {"v": 1, "type": kind, "seq": self.seq, "t_client_ms": time.time() * 1000, **fields}
        await self.ws.send(json.dumps(msg))

    async def drive(self, seconds: float, sign: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            await self.send("command", deadman=True, mode="joint", axes=[0.15 * sign, 0, 0, 0, 0])
            await asyncio.sleep(0.05)
        await self.send("command", deadman=False, mode="joint", axes=[0, 0, 0, 0, 0])

    async def wait_hold(self, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while not self.you_hold and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
        return self.you_hold

    async def close(self) -> None:
        with contextlib.suppress(Exception):
            await self.ws.close()
        self.reader.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await self.reader


async def teleop_episode(url: str, c: Churn) -> None:
    """A drives, B asks for control, A hands it over, B drives; A leaves, then B."""
    a = await _Teleop.open(url, "soak-A")
    b: _Teleop | None = None
    try:
        if not await a.wait_hold(3.0):
            c.bump("lease_first_not_held")
        await a.drive(1.0, 1.0)
        b = await _Teleop.open(url, "soak-B")
        await b.send("lease", action="request")
        await asyncio.sleep(0.3)
        await a.send("lease", action="accept")
        c.bump("lease_passed" if await b.wait_hold(3.0) else "lease_not_passed")
        await b.drive(1.0, -1.0)
    finally:
        await a.close()
        if b is not None:
            await b.close()


def map_file(n: int, seed: int) -> str:
    """A 3dmapdata.txt: a wall 1.5 m in front of the arm (count, then all x, all y, all z)."""
    rng = np.random.default_rng(seed)
    xyz = np.column_stack([np.full(n, 1.5), rng.uniform(-1, 1, n), rng.uniform(0, 1.2, n)])
    return "\n".join([str(n), *(f"{v:.4f}" for v in xyz.T.ravel())]) + "\n"


async def _until_idle(http: httpx.AsyncClient, key: str, timeout_s: float) -> str:
    deadline = time.monotonic() + timeout_s
    status = "timeout"
    while time.monotonic() < deadline:
        with contextlib.suppress(httpx.HTTPError, ValueError):
            status = str(((await http.get("/api/state")).json().get(key) or {}).get("status"))
            if status not in ("running", "executing"):
                return status
        await asyncio.sleep(0.25)
    return status


async def _motion(http: httpx.AsyncClient, i: int, c: Churn) -> None:
    r = await http.post("/api/scans", json=SCANS[i % len(SCANS)])
    c.bump(f"scan_{r.status_code}")
    if r.status_code == 202:
        c.bump(f"scan_{await _until_idle(http, 'scan', 120)}")
    r = await http.post("/api/plans", json=GOALS[i % len(GOALS)])
    c.bump(f"plan_{r.status_code}")
    if r.status_code == 201:
        r = await http.post(f"/api/plans/{r.json()['id']}/execute")
        c.bump(f"execute_{r.status_code}")
        if r.status_code == 202:
            c.bump(f"plan_{await _until_idle(http, 'plan', 60)}")


async def _housekeeping(http: httpx.AsyncClient, i: int, c: Churn) -> None:
    r = await http.post("/api/scans/import", content=map_file(2000, i),
                        headers={"Content-Type": "text/plain"})  # fmt: skip
    c.bump(f"import_{r.status_code}")
    listed = (await http.get("/api/scans")).json()
    scans = listed["scans"] if isinstance(listed, dict) else listed
    done = sorted(int(s["id"]) for s in scans if s.get("status") != "running")
    for scan_id in done[:-KEEP_SCANS]:
        c.bump(f"delete_{(await http.delete(f'/api/scans/{scan_id}')).status_code}")


async def operator_cycle(
    url: str,
    gate: Gate,
    stop: asyncio.Event,
    c: Churn,
    steps: tuple[str, ...] = ("teleop", "motion", "housekeeping"),
) -> None:
    """Teleop with the lease passing, a scan, a plan executed, an import, old scans deleted."""
    async with httpx.AsyncClient(base_url=url, headers=auth(OPERATOR), timeout=60) as http:
        i = 0
        while not stop.is_set():
            for step in steps:
                if stop.is_set():
                    break
                async with gate.client():
                    try:
                        if step == "teleop":
                            await teleop_episode(url, c)
                            await asyncio.sleep(0.5)  # the arm comes to rest before a scan
                        elif step == "motion":
                            await _motion(http, i, c)
                        else:
                            await _housekeeping(http, i, c)
                    except Exception as exc:
                        c.fail(step, exc)
            i += 1
            await _pause(stop, 0.5)
