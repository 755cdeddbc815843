"""A 64-bit capture stamp drawn into the top-left corner of each frame, for glass-to-glass
latency: capture time, frame counter, eye and checksum (WEBSTACK.md §1, "Frames").

Layout: 2 rows x 32 blocks of ``BLOCK_PX`` square (macroblock aligned, so the codec keeps them
sharp), most significant bit first, white = 1. Row 0 holds the low 32 bits of the capture time
in 100 microsecond units of the wall clock (``time.time()``, mod 2**40); row 1 holds the time's
top 8 bits, the 16-bit frame counter, the eye (0 left, 1 right) and a 7-bit checksum (the sum
of the other seven bytes mod 127). ``frontend/video.js`` decodes the same layout.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

U8 = NDArray[np.uint8]

BLOCK_PX = 16
BITS_PER_ROW = 32
WIDTH_PX = BLOCK_PX * BITS_PER_ROW
HEIGHT_PX = 2 * BLOCK_PX
TIME_UNITS_PER_S = 10_000
TIME_MODULUS = 1 << 40


@dataclass(frozen=True)
class Stamp:
    time_units: int  # capture time in 100 us units mod 2**40
    counter: int  # 16-bit frame counter
    eye: int  # 0 left, 1 right

    @classmethod
    def at(cls, t_wall_s: float, counter: int, eye: int) -> Stamp:
        units = round(t_wall_s * TIME_UNITS_PER_S) % TIME_MODULUS
        return cls(units, counter & 0xFFFF, eye & 1)

    def latency_s(self, now_wall_s: float) -> float:
        """Seconds from this stamp's capture time to ``now_wall_s`` (mod the 2**40 wrap)."""
        now_units = round(now_wall_s * TIME_UNITS_PER_S) % TIME_MODULUS
        return ((now_units - self.time_units) % TIME_MODULUS) / TIME_UNITS_PER_S


def _checksum(word0: int, word1_top: int) -> int:
    data = word0.to_bytes(4, "big") + word1_top.to_bytes(3, "big")
    return sum(data) % 127


def encode_words(stamp: Stamp) -> tuple[int, int]:
    word0 = stamp.time_units & 0xFFFFFFFF
    top = ((stamp.time_units >> 32) & 0xFF) << 16 | stamp.counter
    word1 = top << 8 | stamp.eye << 7 | _checksum(word0, top)
    return word0, word1


def _bits(word: int) -> U8:
    return np.array([(word >> (31 - i)) & 1 for i in range(BITS_PER_ROW)], dtype=np.uint8)


def draw(image: U8, stamp: Stamp) -> None:
    """Draw ``stamp`` into ``image`` (H, W, 3) or (H, W) in place; needs W >= 512, H >= 32."""
    if image.shape[0] < HEIGHT_PX or image.shape[1] < WIDTH_PX:
        raise ValueError(f"the stamp needs at least {WIDTH_PX}x{HEIGHT_PX} pixels")
    rows = np.stack([_bits(w) for w in encode_words(stamp)]) * np.uint8(255)  # (2, 32)
    block = np.kron(rows, np.ones((BLOCK_PX, BLOCK_PX), dtype=np.uint8))  # (32, 512)
    if image.ndim == 3:
        image[:HEIGHT_PX, :WIDTH_PX] = block[:, :, None]
    else:
        image[:HEIGHT_PX, :WIDTH_PX] = block


def decode(image: U8) -> Stamp | None:
    """Read the stamp from a frame (H, W, 3) BGR/RGB or (H, W) luma; None if it is not there
    or the checksum fails. Samples each block's centre, so mild compression is harmless."""
    if image.shape[0] < HEIGHT_PX or image.shape[1] < WIDTH_PX:
        return None
    centre = BLOCK_PX // 2
    ys = np.array([centre, BLOCK_PX + centre])
    xs = np.arange(BITS_PER_ROW) * BLOCK_PX + centre
    samples = image[ys[:, None], xs[None, :]]
    luma = samples.mean(axis=-1) if samples.ndim == 3 else samples
    bits = (luma > 127).astype(np.int64)
    word0 = int("".join(map(str, bits[0])), 2)
    word1 = int("".join(map(str, bits[1])), 2)
    top = word1 >> 8
    if word1 & 0x7F != _checksum(word0, top):
        return None
    units = ((top >> 16) & 0xFF) << 32 | word0
    return Stamp(units, top & 0xFFFF, (word1 >> 7) & 1)
