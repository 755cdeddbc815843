"""One H.264 encoder per eye, shared by every viewer (WEBSTACK.md "Multiple viewers").

aiortc encodes once per sender, so each extra viewer would cost a full encode of both eyes.
Here each eye is encoded once, with x264's ``ultrafast`` preset (R3; aiortc's stock encoder
sets no preset and runs x264 at "medium": 12-25 ms per frame instead of 3-5 ms), and the
packets go to every viewer's track; aiortc's sender only packetizes them (``Encoder.pack``).
Baseline profile, no B-frames, ``tune=zerolatency``: nothing waits for a later frame.
"""

from __future__ import annotations

import fractions
from typing import Any

import av
import cv2
import numpy as np
from numpy.typing import NDArray

RTP_CLOCK_HZ = 90_000
TIME_BASE = fractions.Fraction(1, RTP_CLOCK_HZ)


def to_video_frame(bgr: NDArray[np.uint8], pts: int) -> Any:
    """A yuv420p ``av.VideoFrame`` (cv2 converts faster than PyAV's reformat)."""
    yuv = np.asarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2YUV_I420), dtype=np.uint8)
    frame = av.VideoFrame.from_ndarray(yuv, format="yuv420p")
    frame.pts = pts
    frame.time_base = TIME_BASE
    return frame


class EyeEncoder:
    def __init__(self, *, preset: str, rate_hz: float, keyframe_interval_s: float) -> None:
        self.preset = preset
        self.rate_hz = rate_hz
        self.gop_frames = max(1, round(rate_hz * keyframe_interval_s))
        self.bitrate_bps = 2_000_000
        self._codec: Any = None
        self._size = (0, 0)
        self._codec_bitrate = 0
        self.frames = 0

    def encode(self, bgr: NDArray[np.uint8], pts: int, keyframe: bool) -> list[Any]:
        """Encode one frame; returns the ``av.Packet`` list (one packet for x264 zerolatency).
        A size or bitrate change restarts the encoder, which begins with a keyframe."""
        height, width = bgr.shape[:2]
        if (
            self._codec is None
            or self._size != (width, height)
            or (self._codec_bitrate != self.bitrate_bps)
        ):
            self._open(width, height)
        frame = to_video_frame(bgr, pts)
        if keyframe:
            frame.pict_type = av.video.frame.PictureType.I
        packets: list[Any] = list(self._codec.encode(frame))
        self.frames += 1
        return packets

    def _open(self, width: int, height: int) -> None:
        codec = av.CodecContext.create("libx264", "w")
        codec.width, codec.height = width, height
        codec.pix_fmt = "yuv420p"
        codec.bit_rate = self.bitrate_bps
        codec.framerate = fractions.Fraction(round(self.rate_hz), 1)
        codec.time_base = TIME_BASE
        codec.gop_size = self.gop_frames
        # level 3.1 is what browsers offer (profile-level-id 42e01f): up to 1280x720 at 30 Hz;
        # a one-second VBV caps the rate at the target (plain ABR overshoots on keyframes)
        kbps = self.bitrate_bps // 1000
        gop = self.gop_frames
        codec.options = {
            "preset": self.preset,
            "tune": "zerolatency",
            "level": "31",
            "x264-params": f"keyint={gop}:min-keyint={gop}:scenecut=0"
            f":vbv-maxrate={kbps}:vbv-bufsize={kbps}",
        }
        codec.profile = "Baseline"
        # one thread per encoder: the two eyes already encode in parallel on the two cores
        codec.thread_count = 1
        self._codec, self._size, self._codec_bitrate = codec, (width, height), self.bitrate_bps
