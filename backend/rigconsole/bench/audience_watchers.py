"""aiortc subscribers in a process of their own (so their SRTP and jitter-buffer work does not
take the console's GIL when the console runs in the caller's process): the ``audience`` bench
and the Janus test use them. ``watch`` is the process entry point; it reports one dict on its
queue: per subscriber its route, layer, frames per eye (decoded frames with their sizes for the
decoding ones, whole encoded frames for the others), the decoding one's latencies, and the
console's ``/api/video`` as it was while everyone watched.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class WatchPlan:
    url: str
    token: str
    route: str  # "janus" or "direct"
    layers: list[str]  # one per subscriber: "high" or "low"
    decoding: int = 1  # the first this many decode and read the capture stamps
    min_frames: int = 10  # per eye, then the window starts
    window_s: float = 0.0  # after min_frames: how long to count (0: report at once)
    timeout_s: float = 90.0


def _counts(rx: Any) -> list[int]:
    if rx.decode:
        return [rx.count(0), rx.count(1)]
    return [s.frames for s in rx.sinks] or [0, 0]


async def _run(plan: WatchPlan, ready: Any = None) -> dict[str, Any]:
    import httpx

    from rigconsole.video import patches
    from rigconsole.video.receiver import StereoReceiver

    patches.apply(offer_loopback=True, h264_preset="ultrafast", rate_hz=30.0)
    rxs = [
        StereoReceiver(plan.url, plan.token, decode=i < plan.decoding, route=plan.route, layer=lay)
        for i, lay in enumerate(plan.layers)
    ]
    errors: list[str] = []
    live: list[Any] = []
    for rx in rxs:
        try:
            await rx.start()
            live.append(rx)
        except Exception as exc:
            errors.append(f"{type(exc).__name__}: {exc}"[:200])
    deadline = time.monotonic() + plan.timeout_s
    while live and any(min(_counts(rx)) < plan.min_frames for rx in live):
        if time.monotonic() > deadline:
            errors.append(f"not every subscriber reached {plan.min_frames} frames per eye")
            break
        await asyncio.sleep(0.2)
    async with httpx.AsyncClient(base_url=plan.url, timeout=10) as http:
        headers = {"Authorization": f"Bearer {plan.token}"}
        video = (await http.get("/api/video", headers=headers)).json()
    if ready is not None:
        ready.set()  # the window starts: the parent samples CPU over it
    counts0, t0 = [_counts(rx) for rx in live], time.monotonic()
    # latencies over the window; with no window, every frame's
    lat_from = [len(rx.frames) if plan.window_s > 0 else 0 for rx in live]
    await asyncio.sleep(plan.window_s)
    span = max(time.monotonic() - t0, 1e-6)
    counts1 = [_counts(rx) for rx in live]
    out = [
        {
            "layer": rx.layer,
            "decoded": rx.decode,
            "frames_per_eye": c1,
            "fps_per_eye": [round((b - a) / span, 1) for a, b in zip(c0, c1, strict=True)],
            "sizes": sorted({(f.width, f.height) for f in rx.frames}),
            "eyes_seen": sorted({f.eye for f in rx.frames}),
            "latencies_ms": [round(f.latency_s * 1000, 1) for f in rx.frames[start:]],
        }
        for rx, c0, c1, start in zip(live, counts0, counts1, lat_from, strict=True)
    ]
    for rx in live:
        with contextlib.suppress(Exception):
            await rx.close()
    return {"subscribers": out, "errors": errors[:5], "video": video, "connected": len(live)}


def watch(plan: WatchPlan, out: Any, ready: Any = None) -> None:
    """Process entry point: put the report on ``out`` (never hang the parent)."""
    for noisy in ("aioice", "aiortc", "httpx"):
        logging.getLogger(noisy).setLevel(logging.ERROR)
    try:
        out.put(asyncio.run(_run(plan, ready)))
    except Exception as exc:
        out.put({"error": f"{type(exc).__name__}: {exc}"[:300]})


def watch_in_process(plan: WatchPlan) -> tuple[Any, Any, Any]:
    """Start ``watch`` in a spawned process; returns (process, report queue, window-started
    event)."""
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    out, ready = ctx.Queue(), ctx.Event()
    proc = ctx.Process(target=watch, args=(plan, out, ready), daemon=True)
    proc.start()
    return proc, out, ready
