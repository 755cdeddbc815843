"""The rig's state as one typed object (GET /api/state, /ws/state): api/state_schema.py."""

from __future__ import annotations

import math
import time
from typing import Any, TypeVar

from pydantic import BaseModel

from rigconsole.api.state_schema import (
    GuardState,
    LeaseState,
    LoopState,
    PlanProgress,
    PtuLimits,
    PtuStatus,
    RigState,
    RobotState,
    ScanProgress,
    SensorState,
    SimState,
    VideoStats,
)
from rigconsole.rig import RigService

M = TypeVar("M", bound=BaseModel)


def _floats(values: Any) -> list[float]:
    return [float(v) for v in values]


def _num(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def guard_state(rig: RigService) -> GuardState:
    report = rig.guard.report()
    if report is None:
        return GuardState(
            status="starting",
            clearance_m=None,
            margin_m=rig.cfg.guard.base_margin_m,
            override=False,
            no_map=rig.world.current().n_points == 0,
        )
    out = dict(report.__dict__)
    out["status"] = report.status.value
    out["clearance_m"] = None if report.clearance_m is None else _num(report.clearance_m)
    out["closest_point_m"] = list(report.closest_point_m) if report.closest_point_m else None
    out["base_margin_m"] = rig.cfg.guard.base_margin_m
    return GuardState.model_validate(out)


def _optional(model: type[M], value: dict[str, Any] | None) -> M | None:
    return None if value is None else model.model_validate(value)


def build_state(rig: RigService) -> RigState:
    snap = rig.snapshot()
    q = snap.measured_q_rad
    pose = rig.kin.tool_pose(q)
    arm = rig.devices.arm
    pmin, pmax, tmin, tmax = rig.ptu_limits_rad
    pan, tilt = rig.ptu_reading.value
    now = time.monotonic()
    volts = rig.range_reading.value
    robot = RobotState(
        q_rad=_floats(q),
        setpoint_q_rad=_floats(snap.setpoint_q_rad),
        qd_rad_s=_floats(snap.setpoint_qd_rad_s),
        tcp_m=list(pose.position_m),
        tool_pitch_rad=pose.pitch_rad,
        tool_roll_rad=pose.roll_rad,
        homed=arm.homed,
        initialized=arm.initialized,
        busy=arm.busy or rig.operation,
        gripper_m=arm.read_gripper(),
        mode=snap.mode.value,
        speed_level=snap.speed_level,
        speed_fraction=snap.speed_fraction,
        status=snap.status.value,
        command_source=snap.command_source,
    )
    ptu = PtuStatus(
        pan_rad=float(pan),
        tilt_rad=float(tilt),
        limits_rad=PtuLimits(pan_min=pmin, pan_max=pmax, tilt_min=tmin, tilt_max=tmax),
        fault=rig.ptu_reading.fault,
        age_s=now - rig.ptu_reading.t_s if rig.ptu_reading.t_s else None,
    )
    sensors = SensorState(
        voltages_v=_floats(volts),
        distances_m=[_num(d) for d in rig.distances_m(volts)],
        fault=rig.range_reading.fault,
    )
    sim: SimState | None = None
    if rig.devices.sim is not None:
        truth = rig.devices.sim.truth()
        sim = SimState(
            true_clearance_m=_num(float(truth["true_clearance_m"])),
            contacts=int(truth["contacts"]),
            time_scale=rig.cfg.sim.time_scale,
        )
    return RigState(
        robot=robot,
        ptu=ptu,
        sensors=sensors,
        guard=guard_state(rig),
        scan=_optional(ScanProgress, rig.scanner.state()),  # the running (or last) scan
        lease=LeaseState.model_validate(rig.lease.describe()),  # control/lease.py
        plan=_optional(PlanProgress, rig.plans.state()),  # the running (or last) plan
        video=_optional(VideoStats, rig.video.stats() if rig.video is not None else None),
        loop=LoopState(
            rate_hz=rig.cfg.servo.rate_hz,
            tick=snap.tick,
            t_s=snap.t_s,
            **rig.loop.stats.summary(),
        ),
        sim=sim,
    )
