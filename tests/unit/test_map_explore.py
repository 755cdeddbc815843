"""Scan what is unknown: the chosen PTU sector is the one holding the most never-observed
voxels in the sensors' reach, inside the PTU's limits."""

from __future__ import annotations

import numpy as np

from rigconsole.mapping.explore import best_sector, unknown_directions

LIMITS = (-2.77, 2.77, -0.81, 0.52)


def test_the_sector_with_the_most_unknown_voxels_in_reach_wins() -> None:
    rng = np.random.default_rng(2)
    T = np.eye(4)
    T[:3, 3] = [0.1, 0.0, 0.4]

    # a dense unknown patch at pan 0.8, tilt -0.3, 0.5 m away; a sparser one at pan -1.0
    def patch(pan: float, tilt: float, n: int, r: float = 0.5) -> np.ndarray:
        p = pan + rng.uniform(-0.05, 0.05, n)
        t = tilt + rng.uniform(-0.05, 0.05, n)
        d = np.column_stack([np.cos(p) * np.cos(t), np.sin(p) * np.cos(t), np.sin(t)])
        return T[:3, 3] + r * d

    far = patch(0.0, 0.0, 5000, r=1.5)  # more unknown, but out of the sensors' reach
    centres = np.concatenate([patch(0.8, -0.3, 400), patch(-1.0, 0.1, 150), far])
    dirs = unknown_directions(centres, T, 0.1, 0.8)
    assert len(dirs) == 550
    best = best_sector(dirs, LIMITS, 0.175, 0.105)
    assert best is not None and best.unknown_voxels >= 390
    assert abs(best.pan_rad - 0.8) <= 0.175 and abs(best.tilt_rad + 0.3) <= 0.105
    assert LIMITS[2] <= best.tilt_rad <= LIMITS[3]
    assert best_sector(dirs[:0], LIMITS, 0.175, 0.105) is None
