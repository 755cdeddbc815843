"""Each map point's uncertainty u_i, the inflation the collision guard keeps on top of its
margin (the formula is in control/guard.py's docstring):

    u_i = g_i + k * sigma_i + rho_i * tan(beam_half_angle)

- g_i, the local sampling gap, measured from the point's neighbours (collision/gaps.py);
- sigma_i, the range sensor's 1-sigma distance error at the reading's range rho_i: the output
  noise (volts) divided by the calibration curve's slope |dV/dd| there (the GP2D12's curve is
  flat at long range, so far readings are much less certain than near ones);
- the beam term: a reading may come from anywhere across the beam, up to rho tan(half angle)
  off its axis.

Imported maps (and maps made from ground truth in tests) have no sensor origin: only g_i.
Pure: arrays in, arrays out.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from rigconsole.collision.gaps import sampling_gap_m
from rigconsole.config import GuardConfig
from rigconsole.mapping.sensors import Calibration

F64 = NDArray[np.float64]
_SLOPE_STEP_M = 0.005
_MIN_SLOPE_V_PER_M = 0.05  # beyond the curve's end the slope is taken no flatter than this


def range_uncertainty_m(
    points_base_m: F64, origin_base_m: Sequence[float], calibration: Calibration, cfg: GuardConfig
) -> F64:
    """(N, 3) points read from a sensor at ``origin_base_m`` -> (N,) k sigma + the beam term."""
    pts = np.asarray(points_base_m, dtype=np.float64).reshape(-1, 3)
    rho = np.linalg.norm(pts - np.asarray(origin_base_m, dtype=np.float64), axis=1)
    sigma_m = distance_sigma_m(rho, calibration, cfg.range_noise_v)
    out: F64 = cfg.range_sigmas * sigma_m + rho * math.tan(cfg.beam_half_angle_rad)
    return out


def distance_sigma_m(rho_m: F64, calibration: Calibration, noise_v: float) -> F64:
    """(N,) ranges -> (N,) the 1-sigma distance error there: the output noise over the
    calibration curve's slope |dV/dd| (taken no flatter than 0.05 V/m past the curve's end)."""
    rho = np.asarray(rho_m, dtype=np.float64)
    h = _SLOPE_STEP_M
    # inside the curve: a point a little past its end (ranged from the PTU centre, not the
    # sensor) takes the slope at the end
    lo = np.clip(rho - h, calibration.min_range_m, calibration.max_range_m - h)
    hi = np.maximum(np.minimum(rho + h, calibration.max_range_m), lo + 1e-6)
    dv = np.abs(calibration.voltages_v(hi) - calibration.voltages_v(lo))
    slope = np.maximum(dv / (hi - lo), _MIN_SLOPE_V_PER_M)
    out: F64 = noise_v / slope
    return out


def map_inflation_m(
    points_base_m: F64,
    cfg: GuardConfig,
    *,
    origin_base_m: Sequence[float] | None = None,
    calibration: Calibration | None = None,
) -> F64:
    """(N, 3) -> (N,) each point's u_i: the sampling gap, plus the sensor terms when the
    reading's origin (the PTU centre at the scan pose) and the calibration are known."""
    pts = np.asarray(points_base_m, dtype=np.float64).reshape(-1, 3)
    gap = sampling_gap_m(pts, cfg.map_max_gap_m)
    if origin_base_m is None or calibration is None or len(pts) == 0:
        return gap
    out: F64 = gap + range_uncertainty_m(pts, origin_base_m, calibration, cfg)
    return out
