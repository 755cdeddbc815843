"""The rig's state as one JSON-able object (GET /api/state, /ws/state)."""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from rigconsole.collision.gaps import sampling_gap_m
from rigconsole.rig import RigService


def _floats(values: Any) -> list[float]:
    return [float(v) for v in values]


def _num(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def guard_state(rig: RigService) -> dict[str, Any]:
    report = rig.guard.report()
    if report is None:
        return {
            "status": "starting",
            "clearance_m": None,
            "margin_m": rig.cfg.guard.base_margin_m,
            "override": False,
            "no_map": rig.world.current().n_points == 0,
            "uncertainty_m": 0.0,
        }
    out = dict(report.__dict__)
    out["status"] = report.status.value
    out["clearance_m"] = None if report.clearance_m is None else _num(report.clearance_m)
    out["closest_point_m"] = list(report.closest_point_m) if report.closest_point_m else None
    out["base_margin_m"] = rig.cfg.guard.base_margin_m
    return out


def guard_explained(rig: RigService) -> dict[str, Any]:
    """:func:`guard_state` and the map around the closest map point: its point spacing (the
    local sampling gap, collision/gaps.py), measured now from the points within reach."""
    out = guard_state(rig)
    out["point_spacing_m"] = None
    point = out.get("closest_point_m")
    world = rig.world.current()
    if out.get("obstacle") == "point" and point is not None and world.n_points:
        gap_m = rig.cfg.guard.map_max_gap_m
        pts = world.points_m
        near = np.linalg.norm(pts - np.asarray(point), axis=1) <= 2 * gap_m
        local = pts[near]
        if len(local):
            i = int(np.argmin(np.linalg.norm(local - np.asarray(point), axis=1)))
            out["point_spacing_m"] = float(sampling_gap_m(local, gap_m)[i])
    return out


def build_state(rig: RigService) -> dict[str, Any]:
    snap = rig.snapshot()
    q = snap.measured_q_rad
    pose = rig.kin.tool_pose(q)
    arm = rig.devices.arm
    pmin, pmax, tmin, tmax = rig.ptu_limits_rad
    pan, tilt = rig.ptu_reading.value
    now = time.monotonic()
    volts = rig.range_reading.value
    state: dict[str, Any] = {
        "robot": {
            "q_rad": _floats(q),
            "setpoint_q_rad": _floats(snap.setpoint_q_rad),
            "qd_rad_s": _floats(snap.setpoint_qd_rad_s),
            "tcp_m": list(pose.position_m),
            "tool_pitch_rad": pose.pitch_rad,
            "tool_roll_rad": pose.roll_rad,
            "homed": arm.homed,
            "initialized": arm.initialized,
            "busy": arm.busy or rig.operation,
            "gripper_m": arm.read_gripper(),
            "mode": snap.mode.value,
            "speed_level": snap.speed_level,
            "speed_fraction": snap.speed_fraction,
            "status": snap.status.value,
            "command_source": snap.command_source,
        },
        "ptu": {
            "pan_rad": float(pan),
            "tilt_rad": float(tilt),
            "limits_rad": {"pan_min": pmin, "pan_max": pmax, "tilt_min": tmin, "tilt_max": tmax},
            "fault": rig.ptu_reading.fault,
            "age_s": now - rig.ptu_reading.t_s if rig.ptu_reading.t_s else None,
        },
        "sensors": {
            "voltages_v": _floats(volts),
            "distances_m": [_num(d) for d in rig.distances_m(volts)],
            "fault": rig.range_reading.fault,
        },
        "guard": guard_state(rig),
        "scan": rig.scanner.state(),  # the running (or last) scan, or null
        "lease": rig.lease.describe(),  # who holds control (control/lease.py)
        "plan": rig.plans.state(),  # the running (or last) plan and its progress, or null
        "video": rig.video.stats() if rig.video is not None else None,  # video/service.py
        "loop": {
            "rate_hz": rig.cfg.servo.rate_hz,
            "tick": snap.tick,
            "t_s": snap.t_s,
            **rig.loop.stats.summary(),
        },
    }
    if rig.devices.sim is not None:
        truth = rig.devices.sim.truth()
        state["sim"] = {
            "true_clearance_m": _num(float(truth["true_clearance_m"])),
            "contacts": int(truth["contacts"]),
            "time_scale": rig.cfg.sim.time_scale,
        }
    return state
