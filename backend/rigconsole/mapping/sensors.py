"""IR range sensor calibration: output voltage -> distance, and new tables from measurements.

A GP2D12's output is close to linear in x = 1/(d + k) with k = 0.04 m (HARDWARE.md §3.3), so
a table is interpolated linearly between its points in (voltage, x), not in (voltage, d): that
follows the curve's bend between widely spaced points. Readings outside the table's voltage
range (beyond 80 cm, or nearer than 10 cm where the curve folds back) are dropped, never
extrapolated: ``distance_m`` returns None and ``distances_m`` NaN there.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from rigconsole.config import RangeSensorConfig

log = logging.getLogger(__name__)

F64 = NDArray[np.float64]

# the GP2D12 linearization constant (HARDWARE.md §3.3: d[cm] = 33.17 / (V - 0.015) - 4)
LINEARIZE_K_M = 0.04


class Calibration:
    """Voltage -> distance for one sensor, from a table of (voltage, distance) points.

    The table may come in either order (the config's is descending in voltage); distance must
    strictly fall as voltage rises. ``min_range_m``/``max_range_m`` narrow the accepted
    distances further (the table's own range by default).
    """

    def __init__(
        self,
        table_v: Sequence[float],
        table_m: Sequence[float],
        *,
        k_m: float = LINEARIZE_K_M,
        min_range_m: float | None = None,
        max_range_m: float | None = None,
    ) -> None:
        v = np.asarray(table_v, dtype=np.float64)
        d = np.asarray(table_m, dtype=np.float64)
        if v.ndim != 1 or v.shape != d.shape or v.size < 2:
            raise ValueError("table_v and table_m need the same length (at least 2)")
        if not (np.all(np.isfinite(v)) and np.all(np.isfinite(d)) and np.all(d + k_m > 0)):
            raise ValueError("table values must be finite, distances above -k_m")
        order = np.argsort(v)
        v, d = v[order], d[order]
        if np.any(np.diff(v) <= 0) or np.any(np.diff(d) >= 0):
            raise ValueError("distance must strictly decrease as voltage increases")
        self.k_m = k_m
        self._v_asc = v
        self._x_asc = 1.0 / (d + k_m)
        # the config's order: voltage descending, distance ascending
        self.table_v = tuple(float(x) for x in v[::-1])
        self.table_m = tuple(float(x) for x in d[::-1])
        self.min_range_m = float(d[-1]) if min_range_m is None else max(min_range_m, float(d[-1]))
        self.max_range_m = float(d[0]) if max_range_m is None else min(max_range_m, float(d[0]))

    @classmethod
    def from_config(cls, sensor: RangeSensorConfig) -> Calibration:
        return cls(
            sensor.table_v,
            sensor.table_m,
            min_range_m=sensor.min_range_m,
            max_range_m=sensor.max_range_m,
        )

    def distances_m(self, voltages_v: ArrayLike) -> F64:
        """Distances (same shape as ``voltages_v``); NaN outside the table or the range."""
        v = np.asarray(voltages_v, dtype=np.float64)
        x = np.interp(v, self._v_asc, self._x_asc)
        d = 1.0 / x - self.k_m
        inside = (v >= self._v_asc[0]) & (v <= self._v_asc[-1])
        # tiny slack: a reading exactly on the table's end stays in after rounding
        slack = 1e-12
        inside &= (d >= self.min_range_m - slack) & (d <= self.max_range_m + slack)
        result: F64 = np.where(inside, d, np.nan)
        return result

    def distance_m(self, voltage_v: float) -> float | None:
        """Distance for one reading, or None when it is outside the sensor's range."""
        d = float(self.distances_m(voltage_v))
        return None if math.isnan(d) else d

    def voltages_v(self, distances_m: ArrayLike) -> F64:
        """The inverse: the table's voltage at each distance; NaN outside the range."""
        d = np.asarray(distances_m, dtype=np.float64)
        x = 1.0 / (d + self.k_m)
        v = np.interp(x, self._x_asc, self._v_asc)
        inside = (d >= self.min_range_m) & (d <= self.max_range_m)
        result: F64 = np.where(inside, v, np.nan)
        return result


def _pool_adjacent_violators(values: F64, weights: F64) -> list[tuple[int, int, float]]:
    """Weighted least-squares non-increasing fit: blocks (start, stop, value) in order."""
    blocks: list[list[float]] = []  # [start, stop, weighted sum, weight]
    for i, (value, weight) in enumerate(zip(values, weights, strict=True)):
        blocks.append([i, i + 1, float(value * weight), float(weight)])
        while len(blocks) > 1 and blocks[-2][2] / blocks[-2][3] <= blocks[-1][2] / blocks[-1][3]:
            last = blocks.pop()
            blocks[-1][1] = last[1]
            blocks[-1][2] += last[2]
            blocks[-1][3] += last[3]
    return [(int(b[0]), int(b[1]), b[2] / b[3]) for b in blocks]


def _hat_basis(x: F64, knots: F64) -> F64:
    """Linear-spline basis (len(x), len(knots)) on increasing knots; x inside the knots."""
    basis = np.zeros((x.size, knots.size))
    j = np.clip(np.searchsorted(knots, x, side="right") - 1, 0, knots.size - 2)
    t = (x - knots[j]) / (knots[j + 1] - knots[j])
    rows = np.arange(x.size)
    basis[rows, j] = 1.0 - t
    basis[rows, j + 1] = t
    return basis


def calibrate(
    pairs: Iterable[tuple[float, float]],
    *,
    k_m: float = LINEARIZE_K_M,
    max_knots: int = 24,
    resolution_m: float = 1e-4,
) -> Calibration:
    """A calibration from recorded (voltage, true distance) pairs against a flat target.

    Readings at the same distance (within ``resolution_m``) are averaged; a least-squares
    linear spline in x = 1/(d + k) is fitted over the covered distances, with knots at up to
    ``max_knots`` of the measured distances (every one when there are few, so the table then
    holds exactly the averages); the knot voltages are made to fall with distance (weighted
    pool-adjacent-violators; a stretch where they do not fall carries no distance information
    and becomes one point). Raises ValueError for too few or bad pairs.
    """
    data = np.asarray(list(pairs), dtype=np.float64).reshape(-1, 2)
    if not np.all(np.isfinite(data)) or np.any(data[:, 1] <= 0):
        raise ValueError("pairs must be finite, distances positive")
    keys, inverse, counts = np.unique(
        np.round(data[:, 1] / resolution_m), return_inverse=True, return_counts=True
    )
    if keys.size < 2 or max_knots < 2:
        raise ValueError("need readings at two distances at least (and max_knots >= 2)")
    dist = np.bincount(inverse, weights=data[:, 1]) / counts
    volt = np.bincount(inverse, weights=data[:, 0]) / counts
    table_m, table_v = _fit_table(dist, volt, counts.astype(np.float64), k_m, max_knots)
    if len(table_m) < 2:
        raise ValueError("the voltage does not fall with distance: nothing to calibrate")
    log.info(
        "calibrated %d readings at %d distances: %.3f-%.3f m, %d table points",
        *(data.shape[0], keys.size, table_m[0], table_m[-1], len(table_m)),
    )
    return Calibration(table_v, table_m, k_m=k_m)


def _fit_table(
    dist_m: F64, volt_v: F64, weight: F64, k_m: float, max_knots: int
) -> tuple[list[float], list[float]]:
    """(table_m, table_v), distance ascending, from averaged readings at increasing distances:
    a weighted least-squares linear spline in x = 1/(d + k), then made non-increasing."""
    # x falls with distance: reverse so the spline's knots increase
    x, v, w = (1.0 / (dist_m + k_m))[::-1], volt_v[::-1], weight[::-1]
    knot_idx = np.unique(np.round(np.linspace(0, x.size - 1, min(max_knots, x.size))).astype(int))
    knots = x[knot_idx]
    basis = _hat_basis(x, knots)
    sw = np.sqrt(w)[:, None]
    solution = np.linalg.lstsq(basis * sw, v * sw[:, 0], rcond=None)[0]
    knot_v: F64 = np.asarray(solution, dtype=np.float64)[::-1]
    # back in distance order, where the voltage must not rise
    knot_w, knot_x = (basis.T @ w)[::-1], knots[::-1]
    table_m, table_v = [], []
    for start, stop, value in _pool_adjacent_violators(knot_v, knot_w):
        bx = float(np.average(knot_x[start:stop], weights=knot_w[start:stop]))
        table_m.append(1.0 / bx - k_m)
        table_v.append(value)
    return table_m, table_v


def _round_strict(values: Sequence[float], increasing: bool) -> list[float]:
    """Shortest rounding (4+ significant digits) that keeps the values strictly monotone."""
    for digits in range(4, 18):
        rounded = [float(f"{x:.{digits}g}") for x in values]
        diffs = np.diff(rounded)
        if np.all(diffs > 0) if increasing else np.all(diffs < 0):
            return rounded
    return [float(x) for x in values]


def _toml_list(values: Iterable[float]) -> str:
    return "[" + ", ".join(repr(float(x)) for x in values) + "]"


def calibration_to_toml(
    calibration: Calibration,
    *,
    adc_channel: int,
    offset_head_m: tuple[float, float, float],
    comment: str | None = None,
) -> str:
    """A ``[[rig.range.sensors]]`` table for ``config/rig.toml`` holding ``calibration``."""
    table_v = _round_strict(calibration.table_v, increasing=False)
    table_m = _round_strict(calibration.table_m, increasing=True)
    # the accepted range, never wider than the rounded table
    min_m = min(max(round(calibration.min_range_m, 6), table_m[0]), table_m[-1])
    max_m = max(min(round(calibration.max_range_m, 6), table_m[-1]), table_m[0])
    lines = [f"# {line}" for line in (comment or "").splitlines()]
    lines += [
        "[[rig.range.sensors]]",
        f"adc_channel = {int(adc_channel)}",
        f"offset_head_m = {_toml_list(offset_head_m)}",
        f"min_range_m = {min_m!r}",
        f"max_range_m = {max_m!r}",
        f"table_v = {_toml_list(table_v)}",
        f"table_m = {_toml_list(table_m)}",
    ]
    return "\n".join(lines) + "\n"
