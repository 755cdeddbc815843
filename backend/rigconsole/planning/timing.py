"""Time parameterization of a joint-space polyline under the joint speed, acceleration and jerk
limits, with ruckig (jerk-limited, time-optimal, well kept).

Each straight edge becomes one rest-to-rest ruckig profile with *phase synchronization*: every
joint follows the same normalized profile, so the motion stays exactly on the straight edge the
planner checked. Blending corners would be faster but would leave the checked edges; after
shortcutting a path has few corners, so the stops cost little. The result is sampled at the
servo period: the servo loop follows the samples (control/servo.py, TrajectoryCommand).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from ruckig import InputParameter, Result, Ruckig, Synchronization, Trajectory

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class Timed:
    """A trajectory sampled every ``dt_s``: q_rad (K, 5), t_s (K,), waypoint_t_s (W,)."""

    q_rad: F64
    t_s: F64
    waypoint_t_s: F64
    duration_s: float
    dt_s: float


def segment_profile(q0: F64, q1: F64, v_max: F64, a_max: F64, j_max: F64) -> Trajectory:
    otg = Ruckig(5)
    inp = InputParameter(5)
    inp.current_position = q0.tolist()
    inp.target_position = q1.tolist()
    inp.max_velocity = v_max.tolist()
    inp.max_acceleration = a_max.tolist()
    inp.max_jerk = j_max.tolist()
    inp.synchronization = Synchronization.Phase
    traj = Trajectory(5)
    result = otg.calculate(inp, traj)
    if result not in (Result.Working, Result.Finished):
        raise ValueError(f"ruckig could not time the edge: {result}")
    return traj


def profile_positions(traj: Trajectory, k: int, t_s: F64) -> F64:
    """Joint k's position at the times t_s, from the profile's phases (constant jerk each)
    in one numpy pass; :meth:`Trajectory.at_time` per sample (the reference, ~3 us a call)
    where the profile has a brake or acceleration pre-phase (never from rest)."""
    prof = traj.profiles[0][k]
    if prof.brake.duration > 0 or prof.accel.duration > 0:
        return np.array([traj.at_time(float(t))[0][k] for t in t_s])
    dur = np.asarray(prof.t)
    start = np.concatenate([[0.0], np.cumsum(dur)[:-1]])
    i = np.clip(np.searchsorted(start, t_s, side="right") - 1, 0, len(dur) - 1)
    dt = t_s - start[i]
    p, v, a, j = (np.asarray(x)[i] for x in (prof.p[:-1], prof.v[:-1], prof.a[:-1], prof.j))
    out: F64 = p + dt * (v + dt * (a / 2 + dt * j / 6))
    return out


def time_path(
    waypoints_rad: list[F64] | F64,
    *,
    v_max_rad_s: F64,
    a_max_rad_s2: F64,
    jerk_time_s: float,
    dt_s: float,
) -> Timed:
    """Sample the polyline's rest-to-rest, phase-synchronized profile every dt_s.

    Samples of a segment are placed on the straight edge exactly (position = q0 + s (q1 - q0)
    with s from the profile of the joint that moves most), so rounding never leaves the edge.
    """
    wps = np.asarray(waypoints_rad, dtype=np.float64)
    j_max = a_max_rad_s2 / jerk_time_s
    qs, ts, wts = [wps[0][None]], [np.zeros(1)], [0.0]
    t_end = 0.0
    for q0, q1 in itertools.pairwise(wps):
        delta = q1 - q0
        if not np.any(np.abs(delta) > 1e-12):
            continue
        traj = segment_profile(q0, q1, v_max_rad_s, a_max_rad_s2, j_max)
        k = int(np.argmax(np.abs(delta)))
        duration = float(traj.duration)
        n = max(1, int(np.ceil(duration / dt_s - 1e-9)))
        local = np.minimum(np.arange(1, n + 1) * dt_s, duration)
        s = (profile_positions(traj, k, local) - q0[k]) / delta[k]
        s = np.clip(s, 0.0, 1.0)
        s[-1] = 1.0
        qs.append(q0 + s[:, None] * delta)
        ts.append(t_end + local)
        t_end += duration
        wts.append(t_end)
    return Timed(np.concatenate(qs), np.concatenate(ts), np.array(wts), t_end, dt_s)
