"""The low rung of the bitrate ladder: each eye scaled down and encoded once more, for viewers
on thin links (``video.janus.low_layer``).

aiortc cannot simulcast (no RID/multiple-SSRC encodings, WEBSTACK.md §1), so Janus's own
simulcast is out of reach; instead the console publishes two more tracks (left-low, right-low)
to the same VideoRoom feed and each viewer subscribes to the layer it asked for. The pipeline
calls this only while someone watches the low layer. The capture stamp is drawn again at full
block size after scaling (it is 512 px wide, hence ``width_px >= 512``).
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from rigconsole.config import VideoConfig
from rigconsole.hardware.protocols import StereoFrame
from rigconsole.video import barcode
from rigconsole.video.encoder import EyeEncoder


def low_size(width: int, height: int, width_px: int) -> tuple[int, int]:
    """The low layer's size: ``width_px`` wide (never wider than the source), the source's
    aspect ratio, both even (yuv420p)."""
    w = min(width, width_px)
    h = max(barcode.HEIGHT_PX, round(height * w / width))
    return w - w % 2, h - h % 2


class LowLayerEncoder:
    def __init__(self, cfg: VideoConfig) -> None:
        self.layer = cfg.janus.low_layer
        self.encoders = [
            EyeEncoder(
                preset=cfg.h264_preset,
                rate_hz=cfg.rate_hz,
                keyframe_interval_s=cfg.keyframe_interval_s,
            )
            for _ in (0, 1)
        ]
        for enc in self.encoders:
            enc.bitrate_bps = self.layer.bitrate_bps

    def encode(
        self, frame: StereoFrame, stamps: list[barcode.Stamp], pts: int, keyframe: bool
    ) -> list[list[Any]]:
        """Both eyes' low-layer packets (called on the pipeline's encode thread)."""
        out: list[list[Any]] = []
        for eye, img in enumerate((frame.left, frame.right)):
            height, width = img.shape[:2]
            size = low_size(width, height, self.layer.width_px)
            small = np.ascontiguousarray(
                cv2.resize(img, size, interpolation=cv2.INTER_AREA), dtype=np.uint8
            )
            barcode.draw(small, stamps[eye])
            out.append(self.encoders[eye].encode(small, pts, keyframe))
        return out
