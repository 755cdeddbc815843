"""The rig's state as one JSON-able object (GET /api/state, /ws/state)."""

from __future__ import annotations

import math
import time
from typing import Any

from rigconsole.core.state import CoreState
from rigconsole.rig import RigService


def _floats(values: Any) -> list[float]:
    return [float(v) for v in values]


def _num(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def guard_state(rig: RigService, core: CoreState) -> dict[str, Any]:
    report = core.guard
    if report is None:
        return {
            "status": "starting",
            "clearance_m": None,
            "margin_m": rig.cfg.guard.base_margin_m,
            "override": False,
            "no_map": core.world_points == 0,
        }
    out = dict(report.__dict__)
    out["status"] = report.status.value
    out["clearance_m"] = None if report.clearance_m is None else _num(report.clearance_m)
    out["closest_point_m"] = list(report.closest_point_m) if report.closest_point_m else None
    out["base_margin_m"] = rig.cfg.guard.base_margin_m
    return out


def core_state(rig: RigService, core: CoreState) -> dict[str, Any]:
    """The control core process: up or not (and why), its phase, pid and scheduling."""
    client = rig.core
    return {
        "up": client.up,
        "reason": client.down_reason,
        "phase": core.phase if client.up else "core_down",
        "pid": core.pid,
        "shm_name": client.shm_name,
        "restarts": client.restarts,
        "uptime_s": time.monotonic() - core.started_s,
        "web_link_ok": core.web_link_ok,
        "scheduling": core.scheduling,
        "scan_hold": core.scan_hold,
        "driver_timeouts": {"ptu": core.ptu.timeouts, "range": core.ranges.timeouts},
    }


def build_state(rig: RigService) -> dict[str, Any]:
    core = rig.state()
    snap = core.loop
    q = snap.measured_q_rad
    pose = rig.kin.tool_pose(q)
    pmin, pmax, tmin, tmax = core.ptu_limits_rad
    pan, tilt = core.ptu.value
    now = time.monotonic()
    volts = core.ranges.value
    state: dict[str, Any] = {
        "robot": {
            "q_rad": _floats(q),
            "setpoint_q_rad": _floats(snap.setpoint_q_rad),
            "qd_rad_s": _floats(snap.setpoint_qd_rad_s),
            "tcp_m": list(pose.position_m),
            "tool_pitch_rad": pose.pitch_rad,
            "tool_roll_rad": pose.roll_rad,
            "homed": core.homed,
            "initialized": core.initialized,
            "busy": core.busy,
            "gripper_m": core.gripper_m,
            "mode": snap.mode.value,
            "speed_level": snap.speed_level,
            "speed_fraction": snap.speed_fraction,
            "status": snap.status.value,
            "command_source": snap.command_source,
            "phase": core.phase if rig.core.up else "core_down",
            "operation_error": core.operation_error,
        },
        "ptu": {
            "pan_rad": float(pan),
            "tilt_rad": float(tilt),
            "limits_rad": {"pan_min": pmin, "pan_max": pmax, "tilt_min": tmin, "tilt_max": tmax},
            "fault": core.ptu.fault,
            "age_s": now - core.ptu.t_s if core.ptu.t_s else None,
        },
        "sensors": {
            "voltages_v": _floats(volts),
            "distances_m": [_num(d) for d in rig.distances_m(volts)],
            "fault": core.ranges.fault,
        },
        "guard": guard_state(rig, core),
        "scan": rig.scanner.state(),  # the running (or last) scan, or null
        "lease": rig.lease.describe(),  # who holds control (control/lease.py)
        "plan": rig.plans.state(),  # the running (or last) plan and its progress, or null
        "video": rig.video.stats() if rig.video is not None else None,  # video/service.py
        "loop": {
            "rate_hz": rig.cfg.servo.rate_hz,
            "tick": snap.tick,
            "t_s": snap.t_s,
            **core.timing,
        },
        "core": core_state(rig, core),
    }
    if core.sim is not None:
        state["sim"] = {
            "true_clearance_m": _num(core.sim.true_clearance_m),
            "contacts": core.sim.contacts,
            "time_scale": rig.cfg.sim.time_scale,
        }
    return state
