"""Video and 3D viewers for the load and soak benches, in a process of their own (so their
packet handling does not share the load generator's event loop): aiortc WebRTC receivers that
count frames without decoding them (a remote viewer decodes on its own machine), and
protocol-level viser viewers through the console's ``/viz`` proxy (bench/viz_client.py).

``run_viewers`` is the process entry point; it reports one dict on its queue when its window
ends: how many of each connected, how many were still connected at the end, frames and bytes.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from dataclasses import dataclass
from typing import Any

from rigconsole.bench.served import SUPERVISOR, ws_connect
from rigconsole.bench.viz_client import REPLAY_DONE, SUBPROTOCOL, message_types


@dataclass
class VizViewer:
    connected: bool = False
    replayed: bool = False
    closed_early: bool = False
    bytes_total: int = 0
    error: str | None = None


async def viz_viewer(ws_url: str, viewer: VizViewer, stop: asyncio.Event, token: str) -> None:
    """Connect through /viz, read until ``stop``; a close before it counts as a drop."""
    try:
        ws = await ws_connect(
            ws_url,
            token,
            subprotocols=[SUBPROTOCOL],
            max_size=None,
            compression=None,
            open_timeout=20,
        )
    except Exception as exc:
        viewer.error = f"{type(exc).__name__}: {exc}"[:200]
        return
    viewer.connected = True
    try:
        while not stop.is_set():
            try:
                frame = await asyncio.wait_for(ws.recv(), timeout=0.5)
            except TimeoutError:
                continue
            if isinstance(frame, bytes):
                viewer.bytes_total += len(frame)
                if not viewer.replayed and REPLAY_DONE in message_types(frame):
                    viewer.replayed = True
    except Exception as exc:  # closed by the server (or broken) before the window ended
        viewer.closed_early = True
        viewer.error = f"{type(exc).__name__}: {exc}"[:200]
    finally:
        with contextlib.suppress(Exception):
            await ws.close()


async def video_frames(rx: Any) -> int:
    return sum(s.frames for s in rx.sinks)


async def _viewers(
    url: str, n_video: int, n_viz: int, window_s: float, token: str
) -> dict[str, Any]:
    from rigconsole.video.receiver import StereoReceiver

    stop = asyncio.Event()
    host = url.removeprefix("http://")
    viz = [VizViewer() for _ in range(n_viz)]
    tasks = [asyncio.create_task(viz_viewer(f"ws://{host}/viz", v, stop, token)) for v in viz]
    rxs: list[Any] = []
    errors: list[str] = []
    for _ in range(n_video):
        rx = StereoReceiver(url, token, decode=False)
        try:
            await rx.start()
            rxs.append(rx)
        except Exception as exc:
            errors.append(f"{type(exc).__name__}: {exc}"[:200])
            with contextlib.suppress(Exception):
                await rx.close()
    t0 = time.monotonic()
    await asyncio.sleep(min(3.0, window_s / 4))
    frames0 = [await video_frames(rx) for rx in rxs]
    t1 = time.monotonic()
    await asyncio.sleep(max(0.0, window_s - (t1 - t0)))
    frames1 = [await video_frames(rx) for rx in rxs]
    span = time.monotonic() - t1
    states = [rx.pc.connectionState for rx in rxs]
    stop.set()
    await asyncio.gather(*tasks, return_exceptions=True)
    for rx in rxs:
        with contextlib.suppress(Exception):
            await rx.close()
    fps = [(b - a) / 2 / span for a, b in zip(frames0, frames1, strict=True)]
    return {
        "video_requested": n_video,
        "video_connected": len(rxs),
        "video_stayed": sum(s == "connected" and f > 0 for s, f in zip(states, fps, strict=True)),
        "video_fps_per_eye": [round(f, 1) for f in fps],
        "video_errors": errors[:3],
        "viz_requested": n_viz,
        "viz_connected": sum(v.connected for v in viz),
        "viz_replayed": sum(v.replayed for v in viz),
        "viz_stayed": sum(v.connected and not v.closed_early for v in viz),
        "viz_bytes_per_s": round(sum(v.bytes_total for v in viz) / max(window_s, 1e-6)),
        "viz_errors": sorted({v.error for v in viz if v.error})[:3],
    }


def run_viewers(url: str, n_video: int, n_viz: int, window_s: float, out: Any) -> None:
    """Process entry point: watch for ``window_s`` seconds, then put the figures on ``out``."""
    for noisy in ("aioice", "aiortc", "httpx", "websockets"):
        logging.getLogger(noisy).setLevel(logging.WARNING)
    try:
        out.put(asyncio.run(_viewers(url, n_video, n_viz, window_s, SUPERVISOR)))
    except Exception as exc:  # report, never hang the parent
        out.put({"error": f"{type(exc).__name__}: {exc}"[:300]})
