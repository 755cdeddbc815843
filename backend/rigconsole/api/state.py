"""The rig's state as one typed object (GET /api/state, /ws/state): api/state_schema.py.
Built from the control core's newest published state (core/state.py) and the web side's own
services (scans, plans, the lease, video)."""

from __future__ import annotations

import math
import time
from typing import Any, TypeVar

import numpy as np
from pydantic import BaseModel

from rigconsole.api.state_schema import (
    CoreInfo,
    DriverTimeouts,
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
from rigconsole.collision.gaps import sampling_gap_m
from rigconsole.core.state import CoreState
from rigconsole.rig import RigService

M = TypeVar("M", bound=BaseModel)


def _floats(values: Any) -> list[float]:
    return [float(v) for v in values]


def _num(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def _optional(model: type[M], value: dict[str, Any] | None) -> M | None:
    return None if value is None else model.model_validate(value)


def guard_state(rig: RigService, core: CoreState) -> GuardState:
    report = core.guard
    if report is None:
        return GuardState(
            status="starting",
            clearance_m=None,
            margin_m=rig.cfg.guard.base_margin_m,
            override=False,
            no_map=core.world_points == 0,
            uncertainty_m=0.0,
        )
    out = dict(report.__dict__)
    out["status"] = report.status.value
    out["clearance_m"] = None if report.clearance_m is None else _num(report.clearance_m)
    out["closest_point_m"] = list(report.closest_point_m) if report.closest_point_m else None
    out["base_margin_m"] = rig.cfg.guard.base_margin_m
    return GuardState.model_validate(out)


def guard_explained(rig: RigService, core: CoreState) -> GuardState:
    """:func:`guard_state` and the map around the closest map point: its point spacing (the
    local sampling gap, collision/gaps.py), measured now from the points within reach (the
    web process's copy of the map: the same points the core guards against)."""
    out = guard_state(rig, core)
    spacing: float | None = None
    point = out.closest_point_m
    world = rig.world.current()
    if out.obstacle == "point" and point is not None and world.n_points:
        gap_m = rig.cfg.guard.map_max_gap_m
        pts = world.points_m
        near = np.linalg.norm(pts - np.asarray(point), axis=1) <= 2 * gap_m
        local = pts[near]
        if len(local):
            i = int(np.argmin(np.linalg.norm(local - np.asarray(point), axis=1)))
            spacing = float(sampling_gap_m(local, gap_m)[i])
    return out.model_copy(update={"point_spacing_m": spacing})


def core_info(rig: RigService, core: CoreState) -> CoreInfo:
    """The control core process: up or not (and why), its phase, pid and scheduling."""
    client = rig.core
    return CoreInfo(
        up=client.up,
        reason=client.down_reason,
        phase=core.phase if client.up else "core_down",
        pid=core.pid,
        shm_name=client.shm_name,
        restarts=client.restarts,
        uptime_s=time.monotonic() - core.started_s,
        web_link_ok=core.web_link_ok,
        scheduling=core.scheduling,
        scan_hold=core.scan_hold,
        driver_timeouts=DriverTimeouts(ptu=core.ptu.timeouts, range=core.ranges.timeouts),
    )


def build_state(rig: RigService) -> RigState:
    core = rig.state()
    snap = core.loop
    q = snap.measured_q_rad
    pose = rig.kin.tool_pose(q)
    pmin, pmax, tmin, tmax = core.ptu_limits_rad
    pan, tilt = core.ptu.value
    now = time.monotonic()
    volts = core.ranges.value
    robot = RobotState(
        q_rad=_floats(q),
        setpoint_q_rad=_floats(snap.setpoint_q_rad),
        qd_rad_s=_floats(snap.setpoint_qd_rad_s),
        tcp_m=list(pose.position_m),
        tool_pitch_rad=pose.pitch_rad,
        tool_roll_rad=pose.roll_rad,
        homed=core.homed,
        initialized=core.initialized,
        busy=core.busy,
        gripper_m=core.gripper_m,
        mode=snap.mode.value,
        speed_level=snap.speed_level,
        speed_fraction=snap.speed_fraction,
        status=snap.status.value,
        command_source=snap.command_source,
        phase=core.phase if rig.core.up else "core_down",
        operation_error=core.operation_error,
    )
    ptu = PtuStatus(
        pan_rad=float(pan),
        tilt_rad=float(tilt),
        limits_rad=PtuLimits(pan_min=pmin, pan_max=pmax, tilt_min=tmin, tilt_max=tmax),
        fault=core.ptu.fault,
        age_s=now - core.ptu.t_s if core.ptu.t_s else None,
    )
    sensors = SensorState(
        voltages_v=_floats(volts),
        distances_m=[_num(d) for d in rig.distances_m(volts)],
        fault=core.ranges.fault,
    )
    sim: SimState | None = None
    if core.sim is not None:
        sim = SimState(
            true_clearance_m=_num(core.sim.true_clearance_m),
            contacts=core.sim.contacts,
            time_scale=rig.time_scale,
        )
    return RigState(
        robot=robot,
        ptu=ptu,
        sensors=sensors,
        guard=guard_state(rig, core),
        scan=_optional(ScanProgress, rig.scanner.state()),  # the running (or last) scan
        lease=LeaseState.model_validate(rig.lease.describe()),  # control/lease.py
        plan=_optional(PlanProgress, rig.plans.state()),  # the running (or last) plan
        video=_optional(VideoStats, rig.video.stats() if rig.video is not None else None),
        loop=LoopState(rate_hz=rig.cfg.servo.rate_hz, tick=snap.tick, t_s=snap.t_s, **core.timing),
        core=core_info(rig, core),
        sim=sim,
    )
