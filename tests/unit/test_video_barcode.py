"""The capture stamp in each frame's corner survives the codec and refuses corruption."""

from __future__ import annotations

import av
import numpy as np

from rigconsole.video import barcode
from rigconsole.video.encoder import EyeEncoder


def _frame(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.integers(0, 255, (480, 640, 3), dtype=np.uint8)


def test_stamp_round_trips_time_counter_and_eye() -> None:
    img = _frame(0)
    stamp = barcode.Stamp.at(1_765_000_000.1234, counter=65_537, eye=1)
    barcode.draw(img, stamp)
    decoded = barcode.decode(img)
    assert decoded == stamp
    assert decoded.counter == 1 and decoded.eye == 1
    assert abs(decoded.latency_s(1_765_000_000.1734) - 0.05) < 2e-4


def test_stamp_with_a_flipped_bit_is_refused() -> None:
    img = _frame(1)
    barcode.draw(img, barcode.Stamp.at(1_765_000_000.0, counter=7, eye=0))
    img[0:16, 16 * 5 : 16 * 6] = 255 - img[0:16, 16 * 5 : 16 * 6]  # flip bit 5 of row 0
    assert barcode.decode(img) is None


def test_stamp_survives_h264_encoding() -> None:
    enc = EyeEncoder(preset="ultrafast", rate_hz=30, keyframe_interval_s=1.0)
    enc.bitrate_bps = 500_000  # starved: the stamp must still read
    decoder = av.CodecContext.create("h264", "r")
    decoded: list[barcode.Stamp | None] = []
    for i in range(10):
        img = _frame(10 + i)  # noise: the hardest content for the encoder
        barcode.draw(img, barcode.Stamp.at(1_765_000_000.0 + i / 30, counter=i, eye=0))
        for packet in enc.encode(img, pts=i * 3000, keyframe=i == 0):
            for frame in decoder.decode(packet):
                decoded.append(barcode.decode(frame.to_ndarray(format="gray")))
    assert decoded and all(s is not None for s in decoded)
    counters = [s.counter for s in decoded if s is not None]
    assert counters == sorted(counters)
