"""The collision guard, in the servo loop on the simulated arm with a manual clock."""

from __future__ import annotations

import numpy as np
import pytest

from rigconsole.control.commands import Mode
from rigconsole.control.guard import GuardStatus
from rigconsole.control.servo import ServoState
from support.guarded import CFG, make_guarded, wall_points

BASE = CFG.guard.base_margin_m
SCAN = np.array(CFG.arm.named_poses["scan"])


def test_guard_stops_a_full_speed_approach_outside_the_base_margin() -> None:
    g = make_guarded(wall_points(0.56))
    worst = np.inf
    for _ in range(900):
        g.jog(Mode.XYZ, (1, 0, 0, 0, 0), 1)
        worst = min(worst, g.true_clearance_m())
    report = g.guard.report()
    assert report is not None and report.status is GuardStatus.STOPPED
    assert report.closest_capsule is not None and report.obstacle == "point"
    assert BASE <= worst < BASE + 0.02  # it got close, and never too close
    stops = [kind for kind, _, _ in g.events if kind == "guard_stop"]
    assert len(stops) == 1  # one stop, no stop/go chatter while the operator pushes on


def test_nudging_towards_an_obstacle_never_passes_the_base_margin() -> None:
    g = make_guarded(wall_points(0.56))
    worst = np.inf
    for _ in range(120):
        g.jog(Mode.XYZ, (1, 0, 0, 0, 0), 3)  # a short nudge ...
        g.tick(15)  # ... and release (the watchdog brakes)
        worst = min(worst, g.true_clearance_m())
    assert worst >= BASE


def test_a_command_away_from_the_obstacle_moves_the_stopped_arm_at_once() -> None:
    g = make_guarded(wall_points(0.56))
    for _ in range(900):
        g.jog(Mode.XYZ, (1, 0, 0, 0, 0), 1)
    assert g.guard.report().status is GuardStatus.STOPPED  # type: ignore[union-attr]
    assert not np.any(g.loop.snapshot().setpoint_qd_rad_s)  # pushing on, it stays put
    q_before = g.arm.read_joints()
    g.jog(Mode.XYZ, (-1, 0, 0, 0, 0), 1)
    assert np.any(g.loop.snapshot().setpoint_q_rad != q_before)
    g.jog(Mode.XYZ, (-1, 0, 0, 0, 0), 50)
    assert g.true_clearance_m() > BASE + 0.005


def test_moving_tangentially_at_the_same_distance_is_not_stopped() -> None:
    def near_the_wall():  # type: ignore[no-untyped-def]
        g = make_guarded(wall_points(0.56))
        for _ in range(900):
            g.jog(Mode.XYZ, (1, 0, 0, 0, 0), 1)
        g.jog(Mode.XYZ, (-1, 0, 0, 0, 0), 12)  # back off a little
        g.tick(40)
        return g

    along, towards = near_the_wall(), near_the_wall()
    c0 = along.true_clearance_m()
    assert BASE < c0 < BASE + 0.02
    y0 = along.kin.tcp_m(along.arm.read_joints())[1]
    statuses = set()
    for _ in range(100):
        along.jog(Mode.XYZ, (0, 1, 0, 0, 0), 1)  # along the wall
        statuses.add(along.guard.report().status)  # type: ignore[union-attr]
    y1 = along.kin.tcp_m(along.arm.read_joints())[1]
    assert y1 - y0 > 0.03
    assert GuardStatus.STOPPED not in statuses
    assert along.true_clearance_m() >= BASE
    # the same distance and command speed, towards the wall: held back, then stopped
    x0 = towards.kin.tcp_m(towards.arm.read_joints())[0]
    for _ in range(100):
        towards.jog(Mode.XYZ, (1, 0, 0, 0, 0), 1)
    x1 = towards.kin.tcp_m(towards.arm.read_joints())[0]
    assert x1 - x0 < 0.01 < y1 - y0
    for _ in range(400):
        towards.jog(Mode.XYZ, (1, 0, 0, 0, 0), 1)
    assert towards.guard.report().status is GuardStatus.STOPPED  # type: ignore[union-attr]


def test_override_lets_the_arm_into_the_margin_slowly_shows_and_expires() -> None:
    g = make_guarded(wall_points(0.56))
    for _ in range(900):
        g.jog(Mode.XYZ, (1, 0, 0, 0, 0), 1)
    g.guard.set_override(True, by="operator")
    speeds = []
    for _ in range(200):
        g.jog(Mode.XYZ, (1, 0, 0, 0, 0), 1)
        speeds.append(
            np.max(np.abs(g.loop.snapshot().setpoint_qd_rad_s) / g.loop.params.v_max_rad_s)
        )
    report = g.guard.report()
    assert report is not None and report.override and report.status is GuardStatus.OVERRIDE
    assert g.true_clearance_m() < BASE  # inside the margin ...
    assert g.true_clearance_m() >= CFG.guard.override_min_clearance_m  # ... never in contact
    assert max(speeds) <= CFG.guard.override_speed_fraction + 1e-9
    assert [k for k, _, _ in g.events].count("override_on") == 1
    g.clock.advance(CFG.guard.override_timeout_s + 1)
    g.tick()
    assert not g.guard.report().override  # type: ignore[union-attr]
    assert any(k == "override_expired" for k, _, _ in g.events)


def test_without_a_map_motion_waits_for_the_acknowledgement_then_is_capped() -> None:
    g = make_guarded(None)
    g.jog(Mode.JOINT, (1, 0, 0, 0, 0), 40)
    assert float(np.max(np.abs(g.loop.snapshot().setpoint_qd_rad_s))) == 0.0
    g.guard.set_unmapped(True, by="operator")
    g.jog(Mode.JOINT, (1, 0, 0, 0, 0), 80)
    frac = abs(g.loop.snapshot().setpoint_qd_rad_s[0]) / g.loop.params.v_max_rad_s[0]
    assert frac == pytest.approx(CFG.guard.no_map_speed_fraction, rel=1e-6)
    report = g.guard.report()
    assert report is not None and report.no_map and report.status is GuardStatus.NO_MAP


def test_a_large_step_through_a_thin_obstacle_is_caught_by_the_swept_check() -> None:
    q_far = SCAN.copy()
    q_far[0] = 1.2
    g = make_guarded(None)
    # a thin vertical line of points that the forearm sweeps through between the two ends
    p0, p1 = g.capsules.segments(SCAN)
    mid = 0.5 * (p0[4] + p1[4])
    ang = 0.6
    r = np.hypot(mid[0], mid[1])
    line = np.array([[r * np.cos(ang), r * np.sin(ang), z] for z in np.linspace(0.3, 0.8, 60)])
    g = make_guarded(line)
    jump = ServoState(q_far, (q_far - SCAN) / g.dt)
    check = g.guard.check_path(SCAN, jump, g.loop.params)
    assert check.clearance_m < 0
    # both end points alone look clear
    for q in (SCAN, q_far):
        a, b = g.capsules.segments(q)
        end = g.holder.current().clearance(a, b, g.capsules.radius_m, g.capsules.world_mask)
        assert end.clearance_m > BASE


def test_self_collision_of_the_gripper_with_the_ptu_head_is_guarded() -> None:
    g = make_guarded(wall_points(2.0))  # a map far away, so only self-collision matters
    worst = np.inf
    for _ in range(600):
        g.jog(Mode.JOINT, (0, 0, 0, -1, 0), 1)  # fold the wrist back towards the PTU
        worst = min(worst, g.true_clearance_m())
    report = g.guard.report()
    assert report is not None and report.status is GuardStatus.STOPPED
    assert report.obstacle == "self"
    assert worst >= CFG.guard.self_margin_m
