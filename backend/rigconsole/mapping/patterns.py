"""Scan patterns, run through the real PTU and range-sensor drivers.

* main scan (:func:`run_main`): a raster. At each tilt row the PTU pans continuously from one
  side of the sector to the other at the pan speed while readings stream in, each with the PTU
  position read just before and just after the sensors (their mean is the reading's position:
  the old system could not read both at one instant, §4.5); then a tilt step and a pan back.
  With ``adaptive`` the pan speed follows the range (:func:`adaptive_speed`).
* cross pass (``cross``): the same over columns, tilting continuously (the old system's
  proposed fix for false surfaces at edges); its readings carry ``pass_id`` 1.
* local scan (:func:`run_local`): a narrow grid around the current PTU direction, moved step by
  step; at each step 5 or 7 readings, and the mean of the 3 median values is kept
  (:func:`mean_of_middle`).

Every device call takes ``ScanIO.ptu_lock`` for the one command only, so the rig's device
poller and a PTU command from the API interleave with a running scan. Readings are paced on
``ScanIO.clock`` (the simulated devices' clock in simulation), one per sensor period.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable
from contextlib import AbstractContextManager
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from rigconsole.clock import Clock
from rigconsole.hardware.errors import DeviceTimeout
from rigconsole.hardware.protocols import PanTiltDevice, RangeSensorPair
from rigconsole.mapping.sensors import Calibration
from rigconsole.scan_params import LocalScanParams, MainScanParams

F64 = NDArray[np.float64]
logger = logging.getLogger(__name__)
# GP2D12 measurement period (datasheet 38.3 ms): one reading per period
SENSOR_PERIOD_S = 0.0383
# a sweep has reached its end within this angle (the D46's resolution is 0.0009 rad)
END_TOLERANCE_RAD = 0.002
# the adaptive speed is sent only when it differs from the current one by this fraction
SPEED_CHANGE_FRACTION = 0.15
MAX_RANGE_M = 0.80


class Cancelled(Exception):
    """The scan was cancelled; the readings taken so far stay in the log."""


class ArmMoved(Exception):
    """The arm moved during the scan, so the scan pose no longer places the readings."""


@dataclass
class ScanIO:
    ptu: PanTiltDevice
    ranges: RangeSensorPair
    clock: Clock
    ptu_lock: AbstractContextManager[object]
    cancel: threading.Event = field(default_factory=threading.Event)
    period_s: float = SENSOR_PERIOD_S
    sweep_timeout_factor: float = 3.0
    calibrations: tuple[Calibration, ...] = ()
    on_progress: Callable[[float], None] | None = None
    on_position: Callable[[float, float], None] | None = None
    # raises ArmMoved when the arm has left the scan pose (checked before every reading)
    check_still: Callable[[], None] | None = None

    def check(self) -> None:
        if self.cancel.is_set():
            raise Cancelled
        if self.check_still is not None:
            self.check_still()

    def position(self) -> tuple[float, float]:
        with self.ptu_lock:
            pos = _once_more(self.ptu.read_position)
        if self.on_position is not None:
            self.on_position(*pos)
        return pos

    def move(self, pan_rad: float, tilt_rad: float) -> None:
        with self.ptu_lock:
            self.ptu.move_to(pan_rad, tilt_rad)

    def speed(self, pan_rad_s: float, tilt_rad_s: float) -> None:
        with self.ptu_lock:
            self.ptu.set_speed(pan_rad_s, tilt_rad_s)

    def goto(self, pan_rad: float, tilt_rad: float, speed_rad_s: float) -> None:
        """Reposition at ``speed_rad_s`` and wait until there (cancellable between polls)."""
        pan0, tilt0 = self.position()
        self.speed(speed_rad_s, speed_rad_s)
        self.move(pan_rad, tilt_rad)
        expect_s = max(abs(pan_rad - pan0), abs(tilt_rad - tilt0)) / speed_rad_s + 0.5
        deadline_s = self.clock.now() + expect_s * self.sweep_timeout_factor + 1.0
        while True:
            self.check()
            pan, tilt = self.position()
            if abs(pan - pan_rad) < END_TOLERANCE_RAD and abs(tilt - tilt_rad) < END_TOLERANCE_RAD:
                return
            if self.clock.now() > deadline_s:
                raise DeviceTimeout("ptu", "the PTU did not reach its scan start in time")
            self.clock.sleep(self.period_s)

    def voltages(self) -> tuple[float, float]:
        return _once_more(self.ranges.read_voltages)

    def progress(self, fraction: float) -> None:
        if self.on_progress is not None:
            self.on_progress(min(max(fraction, 0.0), 1.0))


def _once_more(read: Callable[[], tuple[float, float]]) -> tuple[float, float]:
    """A query that timed out is asked once more before it counts as a fault: one late reply
    (a loaded host, a noisy line) must not end a minutes-long scan; a dead device still does."""
    try:
        return read()
    except DeviceTimeout as exc:
        logger.warning("scan: %s; asking once more", exc)
        return read()


class ReadingLog:
    """Readings as they come: time (clock s), pan, tilt (rad), volts per sensor, pass id.
    Thread-safe, so a reader (the API, the 3D view) can look at a running scan."""

    def __init__(self) -> None:
        self._rows: list[tuple[float, float, float, float, float, int]] = []
        self._lock = threading.Lock()

    def add(
        self, t_s: float, pan: float, tilt: float, volts: tuple[float, float], pass_id: int
    ) -> None:
        with self._lock:
            self._rows.append((t_s, pan, tilt, volts[0], volts[1], pass_id))

    def __len__(self) -> int:
        return len(self._rows)

    def arrays(self) -> Readings:
        with self._lock:
            a = np.array(self._rows, dtype=np.float64).reshape(-1, 6)
        return Readings(a[:, 0], a[:, 1], a[:, 2], a[:, 3:5], a[:, 5].astype(np.int8))


@dataclass(frozen=True)
class Readings:
    t_s: F64  # (N,)
    pan_rad: F64  # (N,)
    tilt_rad: F64  # (N,)
    volts_v: F64  # (N, 2)
    pass_id: NDArray[np.int8]  # (N,) 0 = horizontal sweeps / local steps, 1 = vertical pass


def mean_of_middle(values: F64, keep: int = 3) -> F64:
    """Along the last axis: sort, keep the ``keep`` median values, average them."""
    v = np.sort(np.asarray(values, dtype=np.float64), axis=-1)
    n = v.shape[-1]
    if not 1 <= keep <= n:
        raise ValueError("keep must be between 1 and the number of values")
    lo = (n - keep) // 2
    result: F64 = np.mean(v[..., lo : lo + keep], axis=-1)
    return result


def adaptive_speed(
    distances_m: F64, params: MainScanParams, max_range_m: float = MAX_RANGE_M
) -> float:
    """Pan speed for the next reading: the fixed speed's angular spacing at ``max_range_m``
    turned into the same spacing on the surface at the farthest valid distance seen now
    (faster at short range); the maximum when nothing is in range."""
    d = np.asarray(distances_m, dtype=np.float64)
    d = d[np.isfinite(d)]
    if d.size == 0:
        return params.adaptive_max_speed_rad_s
    speed = params.pan_speed_rad_s * max_range_m / max(float(np.max(d)), 1e-3)
    return float(min(max(speed, params.pan_speed_rad_s), params.adaptive_max_speed_rad_s))


def _rows(lo: float, hi: float, step: float) -> list[float]:
    n = max(1, math.floor((hi - lo) / step + 1e-6) + 1)  # 1e-6: a whole number of steps
    return [lo + i * step for i in range(n)]


def _distances(io: ScanIO, volts: tuple[float, float]) -> F64:
    return np.array(
        [c.distance_m(v) or math.nan for c, v in zip(io.calibrations, volts, strict=False)]
    )


def sweep(
    io: ScanIO,
    log: ReadingLog,
    start: tuple[float, float],
    end: tuple[float, float],
    *,
    params: MainScanParams,
    pass_id: int,
    progress: Callable[[float], None],
) -> None:
    """One continuous sweep from ``start`` to ``end`` (pan, tilt), recording readings."""
    io.goto(*start, params.reposition_speed_rad_s)
    axis = 0 if pass_id == 0 else 1
    span = abs(end[axis] - start[axis])
    speed = params.pan_speed_rad_s
    if params.adaptive and pass_id == 0:
        speed = params.adaptive_max_speed_rad_s
    fast = params.reposition_speed_rad_s
    io.speed(*((speed, fast) if axis == 0 else (fast, speed)))
    io.move(*end)
    t0 = io.clock.now()
    deadline_s = t0 + (span / params.pan_speed_rad_s + 0.5) * io.sweep_timeout_factor + 1.0
    next_s = t0
    while True:
        io.check()
        a = io.position()
        volts = io.voltages()
        b = io.position()
        pan, tilt = 0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1])
        log.add(io.clock.now(), pan, tilt, volts, pass_id)
        here = (pan, tilt)[axis]
        progress(abs(here - start[axis]) / span if span > 0 else 1.0)
        if abs(b[axis] - end[axis]) < END_TOLERANCE_RAD:
            return
        if params.adaptive and pass_id == 0:
            wanted = adaptive_speed(_distances(io, volts), params)
            if abs(wanted - speed) > SPEED_CHANGE_FRACTION * speed:
                speed = wanted
                io.speed(speed, fast)
        if io.clock.now() > deadline_s:
            raise DeviceTimeout("ptu", "the PTU did not finish a scan sweep in time")
        next_s += io.period_s
        wait_s = next_s - io.clock.now()
        if wait_s > 0:
            io.clock.sleep(wait_s)
        else:
            next_s = io.clock.now()


def main_plan(params: MainScanParams) -> list[tuple[tuple[float, float], tuple[float, float], int]]:
    """The sweeps of a main scan: (start, end, pass id), rows top down, then the columns."""
    p = params
    plan = []
    for i, tilt in enumerate(_rows(p.tilt_min_rad, p.tilt_max_rad, p.tilt_step_rad)[::-1]):
        ends = [(p.pan_min_rad, tilt), (p.pan_max_rad, tilt)]
        a, b = ends if i % 2 == 0 else ends[::-1]
        plan.append((a, b, 0))
    if p.cross:
        for i, pan in enumerate(_rows(p.pan_min_rad, p.pan_max_rad, p.cross_step_rad)):
            ends = [(pan, p.tilt_max_rad), (pan, p.tilt_min_rad)]
            a, b = ends if i % 2 == 0 else ends[::-1]
            plan.append((a, b, 1))
    return plan


def run_main(io: ScanIO, params: MainScanParams, log: ReadingLog) -> None:
    """The raster (and, with ``cross``, the vertical pass); readings go into ``log``."""
    plan = main_plan(params)
    weights = [abs(b[0] - a[0]) + abs(b[1] - a[1]) + 1e-3 for a, b, _ in plan]
    total, done = sum(weights), 0.0
    for (start, end, pass_id), w in zip(plan, weights, strict=True):
        base = done

        def progress(frac: float, base: float = base, w: float = w) -> None:
            io.progress((base + frac * w) / total)

        sweep(io, log, start, end, params=params, pass_id=pass_id, progress=progress)
        done += w
    io.progress(1.0)


def local_plan(
    params: LocalScanParams, centre: tuple[float, float], limits: tuple[float, float, float, float]
) -> list[tuple[float, float]]:
    """The steps of a local scan: a serpentine grid around ``centre``, clipped to the limits."""
    pmin, pmax, tmin, tmax = limits
    pan_lo, pan_hi = (
        max(centre[0] - params.half_width_pan_rad, pmin),
        min(centre[0] + params.half_width_pan_rad, pmax),
    )
    tilt_lo, tilt_hi = (
        max(centre[1] - params.half_width_tilt_rad, tmin),
        min(centre[1] + params.half_width_tilt_rad, tmax),
    )
    pans = _rows(pan_lo, pan_hi, params.step_rad)
    steps = []
    for i, tilt in enumerate(_rows(tilt_lo, tilt_hi, params.step_rad)[::-1]):
        for pan in pans if i % 2 == 0 else pans[::-1]:
            steps.append((pan, tilt))
    return steps


def run_local(
    io: ScanIO,
    params: LocalScanParams,
    log: ReadingLog,
    limits: tuple[float, float, float, float],
    centre_rad: tuple[float, float] | None = None,
) -> None:
    """Step through the local grid (around ``centre_rad``, else the PTU's direction now); at
    each step keep the mean of the 3 median readings."""
    centre = io.position() if centre_rad is None else centre_rad
    steps = local_plan(params, centre, limits)
    for i, (pan, tilt) in enumerate(steps):
        io.goto(pan, tilt, params.reposition_speed_rad_s)
        samples = np.empty((params.repetitions, 2))
        for k in range(params.repetitions):
            io.check()
            if k:
                io.clock.sleep(io.period_s)
            samples[k] = io.voltages()
        kept = mean_of_middle(samples.T, keep=3)
        at = io.position()
        log.add(io.clock.now(), at[0], at[1], (float(kept[0]), float(kept[1])), 0)
        io.progress((i + 1) / len(steps))
    io.goto(*centre, params.reposition_speed_rad_s)
