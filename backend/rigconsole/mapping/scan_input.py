"""One scan as the live map takes it (mapping/livemap.py), from its points, its raw readings and
the arm pose that places them. The scan service builds it from the store, the benchmark and the
tests from simulated readings: the same code either way."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from rigconsole.collision import CapsuleModel
from rigconsole.config import ConsoleConfig
from rigconsole.kinematics.arm import ArmKinematics
from rigconsole.mapping.cloud import pose_base_ptu
from rigconsole.mapping.livemap import ScanInput
from rigconsole.mapping.patterns import Readings
from rigconsole.mapping.rays import readings_to_rays
from rigconsole.mapping.sensors import Calibration
from rigconsole.mapping.uncertainty import range_uncertainty_m

F64 = NDArray[np.float64]


def readings_from_array(a: F64) -> Readings:
    """(R, 6) stored readings (time, pan, tilt, volts x 2, pass) -> :class:`Readings`."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 6)
    return Readings(a[:, 0], a[:, 1], a[:, 2], a[:, 3:5], a[:, 5].astype(np.int8))


def readings_to_array(readings: Readings) -> F64:
    """The inverse of :func:`readings_from_array` (what the store keeps)."""
    out: F64 = np.column_stack(
        [readings.t_s, readings.pan_rad, readings.tilt_rad, readings.volts_v, readings.pass_id]
    ).astype(np.float64)
    return out


def make_scan_input(
    scan_id: int,
    points_m: F64,
    readings: Readings | None,
    q_rad: Sequence[float] | None,
    cfg: ConsoleConfig,
    kin: ArmKinematics,
    capsules: CapsuleModel,
    calibrations: Sequence[Calibration],
) -> ScanInput:
    """Points only (an import: no pose or no calibration) or points + rays + the arm's body."""
    pts = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
    if q_rad is None or not calibrations:
        return ScanInput(scan_id, pts, np.zeros(len(pts)), None)
    q = np.asarray(q_rad, dtype=np.float64)
    T = pose_base_ptu(kin, q, cfg.arm.ptu_mount)
    g = cfg.guard
    terms = range_uncertainty_m(pts, tuple(T[:3, 3]), calibrations[0], g)
    if readings is None:
        return ScanInput(scan_id, pts, terms, None)
    rays = readings_to_rays(
        readings,
        calibrations,
        [s.offset_head_m for s in cfg.rig.range.sensors],
        T,
        cfg.mapping,
        noise_v=g.range_noise_v,
        sigmas=g.range_sigmas,
        veiling_min_angle_rad=cfg.scan.filters.veiling_min_angle_rad,
    )
    p0, p1 = capsules.segments(q)
    return ScanInput(scan_id, pts, terms, rays, (p0, p1, capsules.radius_m))
