"""Readings -> points, and the point filters.

Frames (``T_a_b`` maps points of b into a, as in kinematics/head.py):

* head: the panned and tilted PTU head; a sensor at ``offset_head_m`` reads a distance d along
  the head's +x, so the point is ``offset + d * x``.
* ptu (the frame fixed to the forearm with origin at the PTU rotation centre, the old system's
  frame): the head at pan = tilt = 0; ``pose_ptu_head = Rz(pan) Ry(-tilt)``.
* base: ``pose_base_ptu = T_3^0 @ T_link3_ptu`` with ``T_3^0 = A1 A2 A3`` at the arm pose of the
  scan (the arm is held still while a scan runs, so one pose serves every reading).

Filters, each in config (``[scan.filters]``): the cross-scan filter (a point of one pass needs
a point of the other pass within a radius), the radius outlier filter (isolated points go), and
the sort by measured distance from the sensors, nearest first (the old system's order, so the
nearest points are checked first).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from rigconsole.config import PtuMount
from rigconsole.kinematics.arm import ArmKinematics
from rigconsole.kinematics.head import pose_link3_head_zero
from rigconsole.mapping.patterns import Readings
from rigconsole.mapping.sensors import Calibration
from rigconsole.scan_params import FilterParams

F64 = NDArray[np.float64]
Bools = NDArray[np.bool_]


def pose_ptu_head(pan_rad: F64, tilt_rad: F64) -> F64:
    """(N, 3, 3) rotations of the head in the PTU frame: Rz(pan) @ Ry(-tilt)."""
    cp, sp = np.cos(pan_rad), np.sin(pan_rad)
    ct, st = np.cos(-tilt_rad), np.sin(-tilt_rad)
    n = np.size(pan_rad)
    rz = np.zeros((n, 3, 3))
    rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1], rz[:, 2, 2] = cp, -sp, sp, cp, 1.0
    ry = np.zeros((n, 3, 3))
    ry[:, 0, 0], ry[:, 0, 2], ry[:, 2, 0], ry[:, 2, 2], ry[:, 1, 1] = ct, st, -st, ct, 1.0
    result: F64 = rz @ ry
    return result


def pose_base_ptu(kin: ArmKinematics, q_rad: F64, mount: PtuMount) -> F64:
    """(4, 4) the PTU frame (forearm-fixed, origin at the PTU centre) in the base frame."""
    T_link3_ptu = np.eye(4)
    T_link3_ptu[:3, :3] = pose_link3_head_zero(mount)
    T_link3_ptu[:3, 3] = mount.origin_link3_m
    result: F64 = kin.frames(np.asarray(q_rad, dtype=np.float64))[3] @ T_link3_ptu
    return result


def points_in_ptu(
    pan_rad: F64, tilt_rad: F64, distance_m: F64, offset_head_m: Sequence[float]
) -> F64:
    """(N, 3) points in the PTU frame for one sensor's distances (N,) at (N,) pan/tilt."""
    R = pose_ptu_head(np.asarray(pan_rad, dtype=np.float64), np.asarray(tilt_rad, dtype=np.float64))
    local = np.asarray(offset_head_m, dtype=np.float64)[None, :] + np.outer(
        distance_m, [1.0, 0.0, 0.0]
    )
    result: F64 = np.einsum("nij,nj->ni", R, local)
    return result


def to_base(base2ptu_T: F64, points_ptu_m: F64) -> F64:
    result: F64 = points_ptu_m @ base2ptu_T[:3, :3].T + base2ptu_T[:3, 3]
    return result


@dataclass(frozen=True)
class Cloud:
    """Points of a scan with, per point, the measured range, the pass and the reading index."""

    points_base_m: F64  # (N, 3)
    range_m: F64  # (N,)
    pass_id: NDArray[np.int8]  # (N,)
    reading: NDArray[np.int64]  # (N,) index into the readings
    beam_base: F64  # (N, 3) unit beam direction in the base frame
    sensor: NDArray[np.int8]  # (N,) which sensor

    def take(self, keep: Bools | NDArray[np.int64]) -> Cloud:
        return Cloud(
            self.points_base_m[keep],
            self.range_m[keep],
            self.pass_id[keep],
            self.reading[keep],
            self.beam_base[keep],
            self.sensor[keep],
        )

    @classmethod
    def empty(cls) -> Cloud:
        z = np.empty((0, 3))
        return cls(
            z, np.empty(0), np.empty(0, np.int8), np.empty(0, np.int64), z, np.empty(0, np.int8)
        )

    def __len__(self) -> int:
        return int(self.points_base_m.shape[0])


def readings_to_cloud(
    readings: Readings,
    calibrations: Sequence[Calibration],
    offsets_head_m: Sequence[Sequence[float]],
    base2ptu_T: F64,
) -> Cloud:
    """Every in-range reading of every sensor as a point in the base frame; readings outside
    a sensor's calibrated range (10-80 cm) are dropped, never guessed. Points come sensor by
    sensor, each in reading order."""
    chunks = []
    R = base2ptu_T[:3, :3]
    for s, (cal, offset) in enumerate(zip(calibrations, offsets_head_m, strict=True)):
        d = cal.distances_m(readings.volts_v[:, s])
        ok = np.isfinite(d)
        pan, tilt = readings.pan_rad[ok], readings.tilt_rad[ok]
        pts = to_base(base2ptu_T, points_in_ptu(pan, tilt, d[ok], offset))
        beam = pose_ptu_head(pan, tilt)[:, :, 0] @ R.T
        chunks.append((pts, d[ok], readings.pass_id[ok], np.flatnonzero(ok), beam, s))
    if not chunks:
        return Cloud.empty()
    return Cloud(
        np.concatenate([c[0] for c in chunks]).reshape(-1, 3),
        np.concatenate([c[1] for c in chunks]),
        np.concatenate([c[2] for c in chunks]).astype(np.int8),
        np.concatenate([c[3] for c in chunks]).astype(np.int64),
        np.concatenate([c[4] for c in chunks]).reshape(-1, 3),
        np.concatenate([np.full(len(c[1]), c[5]) for c in chunks]).astype(np.int8),
    )


def veiling_mask(cloud: Cloud, min_angle_rad: float, window: int = 2) -> Bools:
    """True for points that are not *mixed* ("veiling") readings.

    Where a beam sweeps across an edge, part of it on the near surface and part on the far one
    (or beyond the sensor's range), the readings pass through intermediate, false distances:
    along the sweep they form a line nearly parallel to the beam. A point is such a reading when
    the chord between its sweep neighbours ``window`` readings either side (same sensor, same
    pass, at most one reading missing), or between the point and its one neighbour where the
    sweep leaves the sensor's range, lies within ``min_angle_rad`` of its beam. 0 disables.
    """
    n = len(cloud)
    keep = np.ones(n, dtype=bool)
    if min_angle_rad <= 0 or n < window + 1:
        return keep
    p = cloud.points_base_m
    idx = np.arange(n)

    def neighbour(offset: int) -> tuple[NDArray[np.int64], Bools]:
        j = np.clip(idx + offset, 0, n - 1)
        ok = (idx + offset >= 0) & (idx + offset < n)
        ok &= (cloud.sensor[j] == cloud.sensor) & (cloud.pass_id[j] == cloud.pass_id)
        ok &= np.abs(cloud.reading[j] - cloud.reading) <= window + 1
        return j, ok

    (lo, lo_ok), (hi, hi_ok) = neighbour(-window), neighbour(window)
    start = np.where(lo_ok, lo, idx)
    end = np.where(hi_ok, hi, idx)
    chord = p[end] - p[start]
    length = np.linalg.norm(chord, axis=1)
    cos = np.abs(np.sum(chord * cloud.beam_base, axis=1)) / np.maximum(length, 1e-9)
    veiled = (lo_ok | hi_ok) & (length > 1e-6) & (cos > np.cos(min_angle_rad))
    result: Bools = ~veiled
    return result


def radius_outlier_mask(points_m: F64, radius_m: float, min_neighbors: int) -> Bools:
    """True for points with at least ``min_neighbors`` other points within ``radius_m``."""
    n = points_m.shape[0]
    if min_neighbors <= 0 or n == 0:
        return np.ones(n, dtype=bool)
    tree = cKDTree(points_m)
    counts = np.asarray(tree.query_ball_point(points_m, radius_m, return_length=True)) - 1
    result: Bools = counts >= min_neighbors
    return result


def cross_mask(points_m: F64, pass_id: NDArray[np.int8], radius_m: float) -> Bools:
    """True for points that have a point of the *other* pass within ``radius_m``. With only one
    pass present every point is kept (there is nothing to compare against)."""
    a, b = pass_id == 0, pass_id == 1
    keep = np.ones(points_m.shape[0], dtype=bool)
    if not (np.any(a) and np.any(b)):
        return keep
    for mine, other in ((a, b), (b, a)):
        dist, _ = cKDTree(points_m[other]).query(points_m[mine], k=1, distance_upper_bound=radius_m)
        keep[mine] = np.isfinite(dist)
    return keep


def filter_cloud(cloud: Cloud, params: FilterParams) -> Cloud:
    """Mixed (veiling) readings out, the cross-scan filter (when both passes are there),
    isolated points out, sort by range."""
    out = cloud.take(veiling_mask(cloud, params.veiling_min_angle_rad))
    out = out.take(cross_mask(out.points_base_m, out.pass_id, params.cross_radius_m))
    out = out.take(
        radius_outlier_mask(
            out.points_base_m, params.outlier_radius_m, params.outlier_min_neighbors
        )
    )
    if params.sort_by_distance:
        out = out.take(np.argsort(out.range_m, kind="stable"))
    return out


def finite_points(points_m: F64) -> bool:
    return bool(points_m.ndim == 2 and points_m.shape[1] == 3 and np.all(np.isfinite(points_m)))
