"""An aiortc stereo receiver: what the benchmark and the tests use to watch the console the way
a browser does. It offers two recvonly video m-lines, posts the offer to
``/api/webrtc/offer``, decodes every frame and reads its capture stamp (video/barcode.py).

Latency here is capture -> decoded frame returned by ``track.recv()``; it includes aiortc's
jitter buffer, which emits a frame only when the next one starts arriving (about one frame
interval, WEBSTACK.md §1). It needs httpx (the ``test`` extra), as the benchmarks do.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from dataclasses import dataclass, field
from typing import Any

import httpx
import numpy as np
from aiortc import RTCConfiguration, RTCPeerConnection, RTCSessionDescription
from aiortc.mediastreams import MediaStreamError, MediaStreamTrack

from rigconsole.video import barcode


@dataclass
class Received:
    eye: int
    t_wall_s: float  # when the decoded frame came out of recv()
    latency_s: float
    counter: int
    pts: int
    width: int
    height: int


class _CountingSink:
    """Stands in for an aiortc receiver's decoder queue: counts whole encoded frames and drops
    them; the end-of-stream marker still reaches the decoder thread so it exits."""

    def __init__(self, original: Any) -> None:
        self.original = original
        self.frames = 0

    def put(self, item: Any) -> None:
        if item is None:
            self.original.put(None)
        else:
            self.frames += 1

    def get(self) -> Any:  # the decoder thread waits here until the end-of-stream marker
        return self.original.get()


@dataclass
class StereoReceiver:
    base_url: str
    token: str
    preset: str | None = None
    # False: count the frames that arrive but do not decode them (a remote viewer decodes on
    # its own machine; a benchmark on one box should not spend its cores doing it)
    decode: bool = True
    frames: list[Received] = field(default_factory=list)
    undecoded: int = 0
    peer_id: int | None = None
    # an aiortc RTCConfiguration (TURN, relay-only) or None: host candidates only
    rtc_config: Any = None
    # "janus": subscribe through the console's Janus relay (POST /api/janus/subscribe; Janus
    # offers, this receiver answers) instead of a direct peer; ``layer`` picks the ladder rung
    route: str = "direct"
    layer: str = "high"

    def __post_init__(self) -> None:
        # no default public STUN server: host candidates unless a configuration says otherwise
        self.pc = RTCPeerConnection(self.rtc_config or RTCConfiguration(iceServers=[]))
        self.sinks: list[_CountingSink] = []
        self._tasks: list[asyncio.Task[None]] = []

    async def start(self, timeout_s: float = 15.0) -> None:
        @self.pc.on("track")
        def on_track(track: MediaStreamTrack) -> None:
            self._tasks.append(asyncio.ensure_future(self._consume(track)))

        if self.route == "janus":
            await self._start_janus(timeout_s)
        else:
            await self._start_direct(timeout_s)
        if not self.decode:
            for t in self.pc.getTransceivers():
                receiver: Any = t.receiver  # its decoder queue is private: swapped on purpose
                sink = _CountingSink(receiver._RTCRtpReceiver__decoder_queue)
                receiver._RTCRtpReceiver__decoder_queue = sink
                self.sinks.append(sink)

    async def _start_janus(self, timeout_s: float) -> None:
        auth = {"Authorization": f"Bearer {self.token}"}
        async with httpx.AsyncClient(base_url=self.base_url, timeout=timeout_s) as http:
            r = await http.post("/api/janus/subscribe", json={"layer": self.layer}, headers=auth)
            r.raise_for_status()
            offer = r.json()
            self.peer_id = int(offer["id"])
            await self.pc.setRemoteDescription(RTCSessionDescription(offer["sdp"], "offer"))
            await self.pc.setLocalDescription(await self.pc.createAnswer())
            body = {"type": "answer", "sdp": self.pc.localDescription.sdp}
            path = f"/api/janus/subscriptions/{self.peer_id}/answer"
            (await http.post(path, json=body, headers=auth)).raise_for_status()

    async def _start_direct(self, timeout_s: float) -> None:
        for _ in range(2):
            self.pc.addTransceiver("video", direction="recvonly")
        await self.pc.setLocalDescription(await self.pc.createOffer())
        body: dict[str, Any] = {"sdp": self.pc.localDescription.sdp, "type": "offer"}
        if self.preset is not None:
            body["preset"] = self.preset
        async with httpx.AsyncClient(base_url=self.base_url, timeout=timeout_s) as http:
            r = await http.post(
                "/api/webrtc/offer", json=body, headers={"Authorization": f"Bearer {self.token}"}
            )
        r.raise_for_status()
        answer = r.json()
        self.peer_id = int(answer["id"])
        await self.pc.setRemoteDescription(RTCSessionDescription(answer["sdp"], answer["type"]))

    async def _consume(self, track: MediaStreamTrack) -> None:
        with contextlib.suppress(MediaStreamError, asyncio.CancelledError):
            while True:
                frame: Any = await track.recv()
                now = time.time()
                plane = frame.planes[0]
                luma = np.frombuffer(bytes(plane), dtype=np.uint8)
                luma = luma.reshape(frame.height, plane.line_size)[:, : frame.width]
                stamp = barcode.decode(luma)
                if stamp is None:
                    self.undecoded += 1
                    continue
                self.frames.append(
                    Received(stamp.eye, now, stamp.latency_s(now), stamp.counter, frame.pts,
                             frame.width, frame.height)
                )  # fmt: skip

    async def wait_frames(self, count: int, timeout_s: float = 15.0) -> None:
        """Until both eyes have ``count`` more decoded frames than now."""
        start = [self.count(eye) for eye in (0, 1)]
        deadline = time.monotonic() + timeout_s
        while any(self.count(eye) - s < count for eye, s in zip((0, 1), start, strict=True)):
            if time.monotonic() > deadline:
                raise TimeoutError(f"fewer than {count} frames per eye in {timeout_s} s")
            await asyncio.sleep(0.02)

    def count(self, eye: int) -> int:
        return sum(1 for f in self.frames if f.eye == eye)

    async def bytes_received(self) -> int:
        report = await self.pc.getStats()
        return sum(
            int(getattr(s, "bytesReceived", 0) or 0)
            for s in report.values()
            if s.type == "transport"
        )

    async def close(self) -> None:
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        await self.pc.close()
        if self.route == "janus" and self.peer_id is not None:  # Janus would notice, later
            with contextlib.suppress(httpx.HTTPError):
                async with httpx.AsyncClient(base_url=self.base_url, timeout=5) as http:
                    await http.delete(
                        f"/api/janus/subscriptions/{self.peer_id}",
                        headers={"Authorization": f"Bearer {self.token}"},
                    )
