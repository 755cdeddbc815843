"""The two aiortc video tracks (left, right) of one viewer, fed by the shared pipeline.

Each viewer gets its own pair of tracks with a short queue per eye. In fan-out mode the items
are ``av.Packet`` s that aiortc's sender packetizes without encoding; a viewer joins at a
keyframe, and a viewer that falls ``queue_frames`` behind drops its backlog and waits for the
next keyframe (so its picture is never corrupted by a gap) instead of slowing anyone else.
"""

from __future__ import annotations

import asyncio
import collections
from typing import Any

from aiortc.mediastreams import MediaStreamError, MediaStreamTrack

from rigconsole.video.pipeline import StereoPipeline

EYES = ("left", "right")


class EyeTrack(MediaStreamTrack):
    kind = "video"

    def __init__(self, eye: int, loop: asyncio.AbstractEventLoop, queue_frames: int) -> None:
        super().__init__()
        self.eye = eye
        self._loop = loop
        self._queue: collections.deque[Any] = collections.deque()
        self._ready = asyncio.Event()
        self._queue_frames = queue_frames
        self.waiting_for_keyframe = True
        self.delivered = 0
        self.dropped = 0
        self.on_backlog: Any = None  # called when the queue overflowed (asks for a keyframe)

    def push(self, item: Any, keyframe: bool, packets: bool) -> None:
        """On the event loop: queue one item."""
        if self.readyState != "live":
            return
        if packets and self.waiting_for_keyframe:
            if not keyframe:
                self.dropped += 1
                return
            self.waiting_for_keyframe = False
        if len(self._queue) >= self._queue_frames:
            self.dropped += len(self._queue)
            self._queue.clear()
            if packets:
                self.waiting_for_keyframe = not keyframe
                if self.on_backlog is not None:
                    self.on_backlog()
                if not keyframe:
                    self.dropped += 1
                    return
        self._queue.append(item)
        self._ready.set()

    async def recv(self) -> Any:
        while not self._queue:
            if self.readyState != "live":
                raise MediaStreamError
            self._ready.clear()
            await self._ready.wait()
        self.delivered += 1
        return self._queue.popleft()

    def stop(self) -> None:
        super().stop()
        self._queue.clear()
        self._ready.set()  # wake a waiting recv() so it raises


class Viewer:
    """One peer's left/right tracks, subscribed to the pipeline while live."""

    def __init__(
        self, pipeline: StereoPipeline, loop: asyncio.AbstractEventLoop, *, low: bool = False
    ) -> None:
        """``low``: fed the low-bitrate layer (the Janus publisher's second pair of tracks)."""
        self.pipeline = pipeline
        self.low = low
        self._loop = loop
        qf = pipeline.cfg.viewer_queue_frames
        self.tracks = [EyeTrack(eye, loop, qf) for eye in (0, 1)]
        for track in self.tracks:
            track.on_backlog = pipeline.request_keyframe
        self._closed = False
        self._started = False

    def start(self) -> None:
        if not self._started and not self._closed:
            self._started = True
            self.pipeline.subscribe(self, low=self.low)

    def pause(self) -> None:
        """Stop being fed (nobody watches this layer); ``start`` resumes at a keyframe."""
        if self._started and not self._closed:
            self._started = False
            self.pipeline.unsubscribe(self)
            for track in self.tracks:
                track.waiting_for_keyframe = True

    @property
    def feeding(self) -> bool:
        return self._started and not self._closed

    def deliver(self, eye: int, item: Any, keyframe: bool) -> None:
        """Pipeline thread -> this viewer's loop."""
        if self._closed:
            return
        packets = self.pipeline.fanout
        try:
            self._loop.call_soon_threadsafe(self.tracks[eye].push, item, keyframe, packets)
        except RuntimeError:  # the loop closed under us
            self._closed = True

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self.pipeline.unsubscribe(self)
        for track in self.tracks:
            track.stop()
