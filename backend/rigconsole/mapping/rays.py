"""Every reading as a ray (the live map, mapping/occupancy.py): from the sensor, along its beam,
with what the reading says about the space it crossed.

- an echo at distance d: free from ``carve_min_range_m`` to d - slack, occupied at d
  (``hit``); slack = range_sigmas sigma(d) + ``carve_slack_m``, sigma the sensor's distance
  error at d (mapping/uncertainty.py);
- no echo (the output below the curve's far end, 80 cm): free up to the maximum range minus
  the slack there;
- a reading nearer than ``fold_back_m`` (the GP2D12's output folds back under 7.5 cm, so a
  very near target reads as up to ~24 cm), an output above the curve's near end, or a mixed
  ("veiling") reading at an edge (mapping/cloud.py): carves nothing.

Rays come sensor by sensor, each in reading order (like :func:`cloud.readings_to_cloud`).
Pure: arrays in, arrays out.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rigconsole.mapping.cloud import pose_ptu_head, readings_to_cloud, veiling_mask
from rigconsole.mapping.patterns import Readings
from rigconsole.mapping.sensors import Calibration
from rigconsole.mapping.uncertainty import distance_sigma_m
from rigconsole.mapping_config import MappingConfig

F64 = NDArray[np.float64]
Bools = NDArray[np.bool_]


@dataclass(frozen=True)
class Rays:
    origin_m: F64  # (N, 3) sensor origins, base frame
    direction: F64  # (N, 3) unit beam axes
    range_m: F64  # (N,) the reading (echo) or the maximum range (no echo)
    slack_m: F64  # (N,) free space ends this far before range_m
    hit: Bools  # (N,) an echo: the reading's end is occupied evidence
    carves: Bools  # (N,) the ray carves free space

    def __len__(self) -> int:
        return int(self.range_m.shape[0])

    def take(self, keep: Bools | NDArray[np.int64]) -> Rays:
        return Rays(
            self.origin_m[keep],
            self.direction[keep],
            self.range_m[keep],
            self.slack_m[keep],
            self.hit[keep],
            self.carves[keep],
        )

    @classmethod
    def concat(cls, parts: Sequence[Rays]) -> Rays:
        if not parts:
            z = np.empty((0, 3))
            e = np.empty(0, dtype=bool)
            return cls(z, z.copy(), np.empty(0), np.empty(0), e, e.copy())
        return cls(
            np.concatenate([r.origin_m for r in parts]).reshape(-1, 3),
            np.concatenate([r.direction for r in parts]).reshape(-1, 3),
            np.concatenate([r.range_m for r in parts]),
            np.concatenate([r.slack_m for r in parts]),
            np.concatenate([r.hit for r in parts]),
            np.concatenate([r.carves for r in parts]),
        )


def readings_to_rays(
    readings: Readings,
    calibrations: Sequence[Calibration],
    offsets_head_m: Sequence[Sequence[float]],
    T_base_ptu: F64,
    cfg: MappingConfig,
    *,
    noise_v: float,
    sigmas: float,
    veiling_min_angle_rad: float,
) -> Rays:
    """One ray per reading per sensor (see the module's docstring)."""
    parts = []
    R_base_head = T_base_ptu[:3, :3] @ pose_ptu_head(readings.pan_rad, readings.tilt_rad)
    mixed = _mixed(readings, calibrations, offsets_head_m, T_base_ptu, veiling_min_angle_rad)
    for s, (cal, offset) in enumerate(zip(calibrations, offsets_head_m, strict=True)):
        v = readings.volts_v[:, s]
        d = cal.distances_m(v)
        echo = np.isfinite(d)
        far_v = float(cal.voltages_v(cal.max_range_m))
        no_echo = ~echo & (v < far_v)
        rng = np.where(echo, d, cal.max_range_m)
        slack = sigmas * distance_sigma_m(rng, cal, noise_v) + cfg.carve_slack_m
        carves = (echo | no_echo) & (rng >= cfg.fold_back_m) & ~mixed[s]
        origin = R_base_head @ np.asarray(offset, dtype=np.float64) + T_base_ptu[:3, 3]
        parts.append(Rays(origin, R_base_head[:, :, 0].copy(), rng, slack, echo, carves))
    return Rays.concat(parts)


def _mixed(
    readings: Readings,
    calibrations: Sequence[Calibration],
    offsets_head_m: Sequence[Sequence[float]],
    T_base_ptu: F64,
    min_angle_rad: float,
) -> list[Bools]:
    """Per sensor (N,): the echo is a mixed reading at an edge (cloud.veiling_mask)."""
    n = len(readings.pan_rad)
    out = [np.zeros(n, dtype=bool) for _ in calibrations]
    cloud = readings_to_cloud(readings, calibrations, offsets_head_m, T_base_ptu)
    veiled = ~veiling_mask(cloud, min_angle_rad)
    for s in range(len(calibrations)):
        pick = (cloud.sensor == s) & veiled
        out[s][cloud.reading[pick]] = True
    return out
