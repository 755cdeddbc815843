"""Where to look next: the PTU sector with the most never-observed voxels in the sensors'
reach (the "scan what is unknown" action). Pure: arrays in, a direction out.

Every unknown voxel centre between ``min_range_m`` and ``max_range_m`` of the PTU centre is
turned into the (pan, tilt) that points the head's +x at it (pose_ptu_head = Rz(pan) Ry(-tilt),
mapping/cloud.py); sectors the size of a local scan (2 half-widths) are laid on a grid of
half a sector and the fullest one, inside the PTU's limits, wins (ties: the lowest index).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class Sector:
    pan_rad: float
    tilt_rad: float
    unknown_voxels: int


def unknown_directions(centres_base_m: F64, T_base_ptu: F64, min_range_m: float,
                       max_range_m: float) -> F64:  # fmt: skip
    """(N, 3) voxel centres -> (K, 2) (pan, tilt) of those in reach."""
    d = (np.asarray(centres_base_m).reshape(-1, 3) - T_base_ptu[:3, 3]) @ T_base_ptu[:3, :3]
    r = np.linalg.norm(d, axis=1)
    d = d[(r >= min_range_m) & (r <= max_range_m)]
    pan = np.arctan2(d[:, 1], d[:, 0])
    tilt = np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1]))
    out: F64 = np.column_stack([pan, tilt])
    return out


def best_sector(
    directions: F64,
    limits_rad: tuple[float, float, float, float],
    half_pan_rad: float,
    half_tilt_rad: float,
) -> Sector | None:
    """The sector (centre within the PTU's limits) holding the most directions; None if none."""
    if len(directions) == 0:
        return None
    pmin, pmax, tmin, tmax = limits_rad
    hp, ht = max(half_pan_rad, 0.01), max(half_tilt_rad, 0.01)
    pans = np.arange(pmin, pmax + 1e-9, hp)
    tilts = np.arange(tmin, tmax + 1e-9, ht)
    pan, tilt = directions[:, 0], directions[:, 1]
    best: Sector | None = None
    for t in tilts:
        in_tilt = np.abs(tilt - t) <= ht
        if not np.any(in_tilt):
            continue
        p_row = pan[in_tilt]
        for p in pans:
            dp = np.abs((p_row - p + math.pi) % (2 * math.pi) - math.pi)
            n = int(np.count_nonzero(dp <= hp))
            if n > 0 and (best is None or n > best.unknown_voxels):
                best = Sector(float(p), float(t), n)
    return best
