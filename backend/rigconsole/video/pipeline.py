"""The stereo pipeline: one thread reads the camera pair, stamps each eye with the capture
time (video/barcode.py), encodes each eye once (video/encoder.py) and hands the packets to every
subscribed viewer. With ``fanout`` off (or VP8) it hands out raw frames instead and each
viewer's aiortc sender encodes for itself. While a subscriber of the *low* layer exists (the
Janus publisher's low tracks, video/janus.py), each eye is also scaled down, stamped again and
encoded once more at a low bitrate (``video.janus.low_layer``): a bitrate ladder for thin links.

The thread only runs work while someone watches; with no viewer it idles, so an unwatched
console costs the servo loop nothing. The right eye is encoded on a second thread while the
left one is encoded on this one (PyAV releases the GIL while x264 works), so a frame pair
takes about one encode of wall time on two cores.
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, Protocol

from rigconsole.config import VIDEO_PRESETS, VideoConfig
from rigconsole.hardware.protocols import StereoCamera, StereoFrame
from rigconsole.niceness import lower_priority
from rigconsole.video import barcode
from rigconsole.video.encoder import RTP_CLOCK_HZ, EyeEncoder, to_video_frame
from rigconsole.video.layers import LowLayerEncoder

log = logging.getLogger(__name__)
STATS_WINDOW_S = 10.0


class Subscriber(Protocol):
    def deliver(self, eye: int, item: Any, keyframe: bool) -> None:
        """Called on the pipeline thread with an ``av.Packet`` (fan-out) or ``av.VideoFrame``."""
        ...


@dataclass
class _Produced:
    t_s: float  # monotonic time the pair was handed out
    bytes_per_eye: float
    encode_s: float


class StereoPipeline:
    def __init__(self, cfg: VideoConfig, source: StereoCamera) -> None:
        self.cfg = cfg
        self.source = source
        self.fanout = cfg.fanout and cfg.codec == "h264"
        self.preset: str = cfg.default_preset
        self.encoders = [
            EyeEncoder(
                preset=cfg.h264_preset,
                rate_hz=cfg.rate_hz,
                keyframe_interval_s=cfg.keyframe_interval_s,
            )
            for _ in (0, 1)
        ]
        self._subscribers: list[Subscriber] = []
        # taps (the flight recorder) get what viewers get while someone watches, but do not
        # keep the pipeline running by themselves
        self.taps: list[Subscriber] = []
        self._low_subscribers: list[Subscriber] = []
        self.low = LowLayerEncoder(cfg)
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._keyframe = threading.Event()
        self._pool = ThreadPoolExecutor(
            max_workers=2, thread_name_prefix="video-encode", initializer=lower_priority
        )
        self._produced: collections.deque[_Produced] = collections.deque()
        self._t0_s = time.time()
        self.counter = 0
        self.no_signal_frames = 0
        self.signal = True
        self._thread = threading.Thread(target=self._run, name="video-pipeline", daemon=True)
        self._thread.start()

    # ---- viewers -----------------------------------------------------------------------------
    def subscribe(self, sub: Subscriber, *, low: bool = False) -> None:
        """``low``: the low-bitrate layer (fan-out only), encoded only while subscribed."""
        with self._lock:
            if low:
                self._low_subscribers = [*self._low_subscribers, sub]
            else:
                self._subscribers = [*self._subscribers, sub]
        self._keyframe.set()  # a new viewer starts from a keyframe
        self._wake.set()

    def unsubscribe(self, sub: Subscriber) -> None:
        with self._lock:
            self._subscribers = [s for s in self._subscribers if s is not sub]
            self._low_subscribers = [s for s in self._low_subscribers if s is not sub]

    @property
    def subscriber_count(self) -> int:
        return len(self._subscribers) + len(self._low_subscribers)

    def request_keyframe(self) -> None:
        self._keyframe.set()

    def set_preset(self, preset: str) -> None:
        if preset not in VIDEO_PRESETS:
            raise ValueError(f"unknown preset {preset!r}; one of {sorted(VIDEO_PRESETS)}")
        self.preset = preset

    def close(self) -> None:
        self._stop.set()
        self._wake.set()
        self._thread.join(timeout=3.0)
        self._pool.shutdown(wait=True)

    # ---- the thread --------------------------------------------------------------------------
    def _run(self) -> None:
        lower_priority()
        while not self._stop.is_set():
            subs, low_subs = self._subscribers, self._low_subscribers
            if not subs and not low_subs:
                self._wake.wait(0.5)
                self._wake.clear()
                continue
            try:
                self._one_pair(subs, low_subs if self.fanout else [])
            except Exception:  # a bad frame must not end the stream for good
                log.exception("video pipeline step failed")
                time.sleep(0.1)

    def _one_pair(self, subs: list[Subscriber], low_subs: list[Subscriber]) -> None:
        width, height = VIDEO_PRESETS[self.preset]
        frame = self.source.read(width, height)
        self.signal = frame.signal
        if not frame.signal:
            self.no_signal_frames += 1
        self.counter = (self.counter + 1) & 0xFFFF
        for eye, img in enumerate((frame.left, frame.right)):
            barcode.draw(img, barcode.Stamp.at(frame.t_capture_s, self.counter, eye))
        pts = int((frame.t_capture_s - self._t0_s) * RTP_CLOCK_HZ)
        t_enc = time.perf_counter()
        keyframe = self._keyframe.is_set()
        self._keyframe.clear()
        if low_subs:
            stamps = [barcode.Stamp.at(frame.t_capture_s, self.counter, eye) for eye in (0, 1)]
            low = self._pool.submit(self.low.encode, frame, stamps, pts, keyframe)
        if self.fanout:
            items, sizes, keys = self._encode_pair(frame, pts, keyframe)
        else:
            items = [[to_video_frame(img, pts)] for img in (frame.left, frame.right)]
            sizes, keys = [0, 0], [False, False]
        encode_s = time.perf_counter() - t_enc
        _deliver([*subs, *self.taps], items, keys)
        if low_subs:
            low_items = low.result()
            _deliver(low_subs, low_items, [any(p.is_keyframe for p in e) for e in low_items])
        self._record(_Produced(time.monotonic(), sum(sizes) / 2, encode_s))

    def _encode_pair(
        self, frame: StereoFrame, pts: int, keyframe: bool
    ) -> tuple[list[Any], list[int], list[bool]]:
        rate = {str(k): v for k, v in self.cfg.bitrate_bps.items()}[self.preset]
        for enc in self.encoders:
            enc.bitrate_bps = rate
        right = self._pool.submit(self.encoders[1].encode, frame.right, pts, keyframe)
        left_packets = self.encoders[0].encode(frame.left, pts, keyframe)
        packets = [left_packets, right.result()]
        sizes = [sum(p.size for p in eye) for eye in packets]
        keys = [any(p.is_keyframe for p in eye) for eye in packets]
        return packets, sizes, keys

    # ---- figures -----------------------------------------------------------------------------
    def _record(self, item: _Produced) -> None:
        with self._lock:
            self._produced.append(item)
            while self._produced and item.t_s - self._produced[0].t_s > STATS_WINDOW_S:
                self._produced.popleft()

    def stats(self) -> dict[str, Any]:
        """Frames per second produced (mean over the window and the worst whole second),
        encoded megabits per second per eye and the encode wall time per pair."""
        with self._lock:
            items = list(self._produced)
        out: dict[str, Any] = {
            "preset": self.preset,
            "fanout": self.fanout,
            "viewers": self.subscriber_count,
            "low_layer_subscribers": len(self._low_subscribers),
            "signal": self.signal,
        }
        if len(items) < 2:
            return {**out, "fps": 0.0, "fps_min": 0.0, "mbps_per_eye": 0.0, "encode_ms": None}
        span = items[-1].t_s - items[0].t_s
        fps = (len(items) - 1) / span if span > 0 else 0.0
        per_second = collections.Counter(int(i.t_s - items[0].t_s) for i in items)
        whole = [per_second[s] for s in range(int(span))]
        return {
            **out,
            "fps": round(fps, 2),
            "fps_min": float(min(whole)) if whole else round(fps, 2),
            # per-viewer encoding (fan-out off): the bytes are each sender's, unknown here
            "mbps_per_eye": round(sum(i.bytes_per_eye for i in items[1:]) * 8 / span / 1e6, 3)
            if span > 0 and self.fanout
            else None,
            "encode_ms": round(1000 * sum(i.encode_s for i in items) / len(items), 2),
        }


def _deliver(subs: list[Subscriber], items: list[list[Any]], keys: list[bool]) -> None:
    for sub in subs:
        for eye in (0, 1):
            for item in items[eye]:
                sub.deliver(eye, item, keys[eye])
