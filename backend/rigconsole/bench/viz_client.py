"""A protocol-level viser viewer for the ``viz`` bench: a raw WebSocket that decodes viser's
wire format (16-byte header, zstd-compressed msgpack, raw binary buffers) without a browser.

Runs in the bench process (first-scene timing) or in a separate process (many viewers, so
their decoding does not share the console's GIL).
"""

from __future__ import annotations

import asyncio
import time
from dataclasses import dataclass, field
from typing import Any

import msgspec
import zstandard

SUBPROTOCOL = "viser-v1.1.1"
REPLAY_DONE = "ReplayDoneMessage"


def message_types(frame: bytes) -> list[str]:
    """The message types in one viser window (the binary buffers after it are skipped)."""
    size = int.from_bytes(frame[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(frame[16 : 16 + size])
    decoded = msgspec.msgpack.decode(inner)
    return [str(m.get("type", "")) for m in decoded.get("messages", ())]


@dataclass
class Viewer:
    """Bytes and windows received; ``replayed_at`` once the initial scene has arrived."""

    started_at: float = field(default_factory=time.perf_counter)
    replayed_at: float | None = None
    bytes_total: int = 0
    windows: int = 0
    bytes_after_replay: int = 0
    types: dict[str, int] = field(default_factory=dict)


async def first_scene_s(
    url: str, *, headers: dict[str, str] | None = None, timeout_s: float = 30.0
) -> tuple[float, int, bool]:
    """Connect and read until the replay is done: (seconds, bytes, saw a point cloud).
    ``headers``: e.g. ``Authorization: Bearer`` for the console's /viz proxy."""
    import websockets

    viewer = Viewer()
    async with websockets.connect(
        url,
        subprotocols=[SUBPROTOCOL],  # type: ignore[list-item]
        max_size=None,
        compression=None,
        open_timeout=timeout_s,
        additional_headers=headers,
    ) as ws:
        while viewer.replayed_at is None:
            frame = await asyncio.wait_for(ws.recv(), timeout=timeout_s)
            assert isinstance(frame, bytes)
            viewer.bytes_total += len(frame)
            for kind in message_types(frame):
                viewer.types[kind] = viewer.types.get(kind, 0) + 1
                if kind == REPLAY_DONE:
                    viewer.replayed_at = time.perf_counter()
    elapsed = viewer.replayed_at - viewer.started_at
    return elapsed, viewer.bytes_total, "PointCloudMessage" in viewer.types


async def _drain(
    url: str, headers: dict[str, str] | None, viewer: Viewer, stop: asyncio.Event
) -> None:
    import websockets

    async with websockets.connect(
        url,
        subprotocols=[SUBPROTOCOL],  # type: ignore[list-item]
        max_size=None,
        compression=None,
        additional_headers=headers,
    ) as ws:
        while not stop.is_set():
            try:
                frame = await asyncio.wait_for(ws.recv(), timeout=0.5)
            except TimeoutError:
                continue
            assert isinstance(frame, bytes)
            viewer.bytes_total += len(frame)
            viewer.windows += 1
            if viewer.replayed_at is None:
                if REPLAY_DONE in message_types(frame):
                    viewer.replayed_at = time.perf_counter()
            else:
                viewer.bytes_after_replay += len(frame)


async def _viewers(
    url: str, headers: dict[str, str] | None, n: int, settle_s: float, window_s: float
) -> list[dict[str, Any]]:
    viewers = [Viewer() for _ in range(n)]
    stop = asyncio.Event()
    tasks = [asyncio.create_task(_drain(url, headers, v, stop)) for v in viewers]
    await asyncio.sleep(settle_s)
    for v in viewers:
        v.bytes_after_replay = 0
    t0 = time.perf_counter()
    await asyncio.sleep(window_s)
    counted = [v.bytes_after_replay for v in viewers]
    elapsed = time.perf_counter() - t0
    stop.set()
    await asyncio.gather(*tasks, return_exceptions=True)
    return [
        {"bytes_per_s": b / elapsed, "replayed": v.replayed_at is not None}
        for b, v in zip(counted, viewers, strict=True)
    ]


def run_viewers(
    url: str, headers: dict[str, str] | None, n: int, settle_s: float, window_s: float, out: Any
) -> None:
    """Process entry point: n viewers; after ``settle_s`` count bytes for ``window_s``."""
    out.put(asyncio.run(_viewers(url, headers, n, settle_s, window_s)))
