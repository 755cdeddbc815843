"""How much of its pattern a scan covered: readings taken against readings planned, the
largest angular gap, and which parts must be scanned again.

A main scan plans its sweeps (``patterns.main_plan``); along a sweep the readings should come
``spacing = pan speed x sensor period`` apart (the adaptive speed's maximum with
``adaptive``). A sweep's *gaps* are the angles between neighbouring readings along it, and from
its two ends to the first and last reading; the part of a gap beyond twice the spacing was not
sampled at the pattern's density. Coverage is one minus that unsampled angle over the whole
pattern's angle. A reading belongs to the sweep it lies on: its pass (horizontal rows, or
vertical columns of the cross pass) and the nearest row (column) within half a step.

A local scan plans a grid of steps (``patterns.local_plan``); a step is covered when a reading
lies within half a step of it. Coverage is covered steps over planned steps; the largest gap
is the longest run of missing steps along a row, in radians.

A scan read faster than the sensor measures (the GP2D12 gives a new value every 38.3 ms;
readings in between repeat the held value) says so: ``faster_than_sensor``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rigconsole.mapping.patterns import SENSOR_PERIOD_S, Readings, grid_lines, local_plan, main_plan
from rigconsole.scan_params import LocalScanParams, MainScanParams

_DENSITY_SLACK = 2.0  # a gap up to this many spacings is still "sampled at the density"


@dataclass(frozen=True)
class Coverage:
    readings_taken: int
    readings_planned: int
    fraction: float  # 0..1 of the pattern sampled at its planned density
    largest_gap_rad: float
    missing: tuple[int, ...]  # sweeps (main) or steps (local) to scan again
    min_interval_s: float | None  # shortest time between two readings (None: < 2 readings)
    faster_than_sensor: bool

    def to_json(self) -> dict[str, object]:
        return {
            "readings_taken": self.readings_taken,
            "readings_planned": self.readings_planned,
            "fraction": round(self.fraction, 4),
            "largest_gap_rad": round(self.largest_gap_rad, 5),
            "missing": list(self.missing),
            "min_interval_s": self.min_interval_s,
            "faster_than_sensor": self.faster_than_sensor,
        }


def _timing(readings: Readings, sensor_period_s: float) -> tuple[float | None, bool]:
    t = np.sort(readings.t_s)
    if t.size < 2:
        return None, False
    dt = np.diff(t)
    return float(np.min(dt)), bool(np.median(dt) < 0.9 * sensor_period_s)


def _sweep_gaps(positions: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """The angles between neighbouring readings on [lo, hi], the two ends included."""
    inside = np.sort(positions[(positions >= lo - 1e-9) & (positions <= hi + 1e-9)])
    return np.diff(np.concatenate(([lo], inside, [hi])))


def main_coverage(
    readings: Readings, params: MainScanParams, sensor_period_s: float = SENSOR_PERIOD_S
) -> Coverage:
    speed = params.adaptive_max_speed_rad_s if params.adaptive else params.pan_speed_rad_s
    spacing = speed * sensor_period_s
    plan = main_plan(params)
    tilts = grid_lines(params.tilt_min_rad, params.tilt_max_rad, params.tilt_step_rad)
    pans = grid_lines(params.pan_min_rad, params.pan_max_rad, params.cross_step_rad)
    planned = taken = 0
    span_total = unsampled = largest = 0.0
    missing: list[int] = []
    for index, (start, end, pass_id) in enumerate(plan):
        along, across = (0, 1) if pass_id == 0 else (1, 0)
        line = start[across]
        step = params.tilt_step_rad if pass_id == 0 else params.cross_step_rad
        lines = tilts if pass_id == 0 else pans
        pos = np.column_stack([readings.pan_rad, readings.tilt_rad])
        near = np.abs(pos[:, across] - line) <= min(step, _min_gap(lines)) / 2 + 1e-9
        mine = pos[(readings.pass_id == pass_id) & near, along]
        lo, hi = sorted((start[along], end[along]))
        gaps = _sweep_gaps(mine, lo, hi)
        n_planned = int(np.floor((hi - lo) / spacing + 1e-6)) + 1
        planned += n_planned
        taken += min(n_planned, int(mine.size))
        lost = float(np.sum(np.maximum(gaps - _DENSITY_SLACK * spacing, 0.0)))
        span_total += hi - lo
        unsampled += lost
        largest = max(largest, float(np.max(gaps)) if gaps.size else hi - lo)
        if lost > 0.0:
            missing.append(index)
    fraction = 1.0 - unsampled / span_total if span_total > 0 else (1.0 if taken else 0.0)
    min_dt, fast = _timing(readings, sensor_period_s)
    return Coverage(taken, planned, max(0.0, fraction), largest, tuple(missing), min_dt, fast)


def _min_gap(lines: list[float]) -> float:
    return float(np.min(np.diff(lines))) if len(lines) > 1 else np.inf


def local_coverage(
    readings: Readings,
    params: LocalScanParams,
    centre: tuple[float, float],
    limits: tuple[float, float, float, float],
    reading_period_s: float = SENSOR_PERIOD_S,
    sensor_period_s: float = SENSOR_PERIOD_S,
) -> Coverage:
    steps = np.array(local_plan(params, centre, limits), dtype=np.float64).reshape(-1, 2)
    pos = np.column_stack([readings.pan_rad, readings.tilt_rad])
    covered = np.zeros(len(steps), dtype=bool)
    if pos.size:
        d = np.max(np.abs(steps[:, None, :] - pos[None, :, :]), axis=2)
        covered = np.min(d, axis=1) <= params.step_rad / 2 + 1e-9
    largest = 0.0
    for tilt in np.unique(steps[:, 1]):
        run = 0
        for ok in covered[steps[:, 1] == tilt][np.argsort(steps[steps[:, 1] == tilt, 0])]:
            run = 0 if ok else run + 1
            largest = max(largest, (run + 1) * params.step_rad if run else 0.0)
    missing = tuple(int(i) for i in np.flatnonzero(~covered))
    fraction = float(np.mean(covered)) if len(steps) else 1.0
    min_dt, _ = _timing(readings, sensor_period_s)
    # a step's repetitions are read ``reading_period_s`` apart (one logged reading per step)
    fast = reading_period_s < 0.9 * sensor_period_s
    return Coverage(int(np.sum(covered)), len(steps), fraction, largest, missing, min_dt, fast)
