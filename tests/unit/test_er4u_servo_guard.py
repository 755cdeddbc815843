"""The servo loop drives the native driver on the emulated Controller-USB with the collision
guard active (manual clock, the loop at the controller's period): a full-speed approach to a
wall stops outside the base margin, judged by the emulated motors' true positions, and the
stream keeps the controller's queue short."""

from __future__ import annotations

import numpy as np
import pytest

from rigconsole.collision import CapsuleModel, CollisionWorld, WorldHolder
from rigconsole.control.commands import Mode, ServoStatus
from rigconsole.control.guard import CollisionGuard, GuardStatus
from rigconsole.control.loop import ServoLoop
from rigconsole.kinematics import ArmKinematics
from rigconsole.mapping.uncertainty import map_inflation_m
from support.er4u import CFG, ER4U, homed_rig
from support.guarded import wall_points

SCAN = np.array(CFG.arm.named_poses["scan"])
SERVO = CFG.servo.model_copy(update={"rate_hz": 1000.0 / ER4U.pc_period_ms})


@pytest.mark.timeout(600)  # 700 guarded ticks with a brute-force truth check each
def test_a_guarded_approach_through_the_usb_driver_stops_outside_the_margin() -> None:
    rig = homed_rig()
    rig.emu.place_true(list(rig.arm.scaling.counts_exact(SCAN)) + rig.emu.true_counts()[5:])
    kin = ArmKinematics(CFG.arm)
    capsules = CapsuleModel(CFG.arm, kin)
    pts = wall_points(0.56)
    holder = WorldHolder(world=CollisionWorld.build(
        pts, floor_z_m=CFG.guard.floor_z_m, horizon_m=CFG.guard.horizon_m,
        inflation_m=map_inflation_m(pts, CFG.guard)))  # fmt: skip
    guard = CollisionGuard(CFG.guard, capsules, holder, rig.clock)
    loop = ServoLoop(CFG.arm, SERVO, rig.arm, kin, rig.clock, guard=guard)
    loop.set_speed_level(len(SERVO.speed_levels) - 1)
    loop.request_resync()
    dt = loop.params.dt_s
    worst, moved = np.inf, 0.0
    q_start = None
    for _ in range(700):
        loop.command_velocity(Mode.XYZ, (1, 0, 0, 0, 0), source="teleop")
        rig.clock.advance(dt)
        snap = loop.tick()
        assert snap.status is not ServoStatus.FAULT
        assert rig.emu.queued() <= ER4U.manual_buffers
        q_true = rig.arm.scaling.q_from_counts(np.array(rig.emu.true_counts()[:5]))
        q_start = q_true if q_start is None else q_start
        moved = max(moved, float(np.max(np.abs(q_true - q_start))))
        p0, p1 = capsules.segments(q_true)
        c = holder.current().clearance_brute(p0, p1, capsules.radius_m, capsules.world_mask)
        worst = min(worst, c.clearance_m)
    report = guard.report()
    assert report is not None and report.status is GuardStatus.STOPPED
    assert moved > 0.05  # it drove towards the wall through the driver
    assert CFG.guard.base_margin_m <= worst < CFG.guard.base_margin_m + 0.03


def test_a_controller_fault_mid_move_reports_the_measured_pose_not_the_setpoint() -> None:
    """The tick that meets a latched fault reports what the controller last measured: the
    setpoint runs ahead of the arm while it moves, and reporting it would show a jump (and a
    later creep back) that the arm never made."""
    rig = homed_rig()
    kin = ArmKinematics(CFG.arm)
    loop = ServoLoop(CFG.arm, SERVO, rig.arm, kin, rig.clock)
    loop.set_speed_level(len(SERVO.speed_levels) - 1)
    loop.request_resync()
    dt = loop.params.dt_s
    for _ in range(30):  # under way: the controller lags the streamed setpoint
        loop.command_velocity(Mode.JOINT, (1, 0, 0, 0, 0), source="teleop")
        rig.clock.advance(dt)
        snap = loop.tick()
    assert abs(snap.setpoint_q_rad[0] - snap.measured_q_rad[0]) > 1e-4
    rig.emu.inject_impact(1)
    rig.clock.advance(dt)
    faulted = loop.tick()
    assert faulted.status is ServoStatus.FAULT
    reported = rig.arm.scaling.q_from_counts(np.array(rig.arm.last_status().counts[:5]))  # type: ignore[union-attr]
    np.testing.assert_array_equal(faulted.measured_q_rad, reported)
    rig.clock.advance(dt)
    after = loop.tick()  # not ready now: the same counts, nothing moves
    np.testing.assert_array_equal(after.measured_q_rad, faulted.measured_q_rad)
