"""Executing a planned trajectory through the servo loop, the guard active (manual clock)."""

from __future__ import annotations

import numpy as np

from rigconsole.control.commands import Mode, ServoStatus, TrajectoryCommand
from rigconsole.control.guard import GuardStatus
from rigconsole.planning.planner import Limits, plan_motion
from rigconsole.planning.scenes import scene_points
from support.guarded import CFG, Guarded, make_guarded

HOME = np.array(CFG.arm.named_poses["home"])
SCAN = np.array(CFG.arm.named_poses["scan"])
# TCP (0.2, 0.5, 0.3) behind the pipe: the straight joint-space edge from home is not clear
GOAL = np.array([1.19, -0.513, 0.923, -1.48, 0.0])


def _map() -> np.ndarray:
    return scene_points("wall_pipe", 0.01, np.random.default_rng(0))


def _plan(g: Guarded, goal: np.ndarray) -> np.ndarray:
    p = g.loop.params
    limits = Limits(p.v_max_rad_s, p.a_max_rad_s2 * 0.95, p.dt_s)
    planned = plan_motion(CFG.arm, CFG.guard, CFG.planning, g.capsules, g.holder.current(),
                          g.arm.read_joints(), [goal], limits, rng=np.random.default_rng(0),
                          kin=g.kin, safe_without_map=True)  # fmt: skip
    return planned.timed.q_rad


def _clearance_m(g: Guarded) -> float:
    """Exact clearance of the measured arm to the map (the unbounded query, which the
    collision tests hold equal to the brute-force reference) and to itself."""
    p0, p1 = g.capsules.segments(g.arm.read_joints())
    world = g.holder.current().clearance(p0, p1, g.capsules.radius_m, g.capsules.world_mask,
                                         horizon_m=np.inf)  # fmt: skip
    self_c, _ = g.capsules.self_clearance(p0, p1)
    return min(world.clearance_m, float(self_c))


def _run(g: Guarded, max_ticks: int) -> float:
    worst = np.inf
    for _ in range(max_ticks):
        g.tick()
        worst = min(worst, _clearance_m(g))
        if g.loop.current_command() is None:
            break
    return worst


def test_a_planned_trajectory_reaches_the_goal_without_coming_near_the_map() -> None:
    g = make_guarded(_map(), q0=HOME)
    samples = _plan(g, GOAL)
    cmd = g.loop.command_trajectory(samples, plan_id=1)
    assert isinstance(cmd, TrajectoryCommand)
    g.tick()
    assert g.loop.snapshot().status is ServoStatus.PLAN
    worst = _run(g, len(samples) * 3)
    assert g.loop.current_command() is None  # done
    assert np.allclose(g.arm.read_joints(), GOAL, atol=2e-3)
    assert worst >= CFG.guard.base_margin_m
    assert not any(kind == "guard_stop" for kind, _, _ in g.events)


def test_on_schedule_the_servo_follows_the_samples_tick_by_tick() -> None:
    g = make_guarded(_map(), q0=HOME)
    samples = _plan(g, SCAN)
    g.loop.command_trajectory(samples)
    for k in range(1, min(60, len(samples))):
        g.tick()
        assert np.allclose(g.loop.snapshot().setpoint_q_rad, samples[k], atol=1e-9)


def test_an_obstacle_added_to_the_map_during_execution_stops_the_arm() -> None:
    pts = _map()
    g = make_guarded(pts, q0=HOME)
    samples = _plan(g, GOAL)
    g.loop.command_trajectory(samples)
    g.tick(len(samples) // 4)
    # an obstacle appears on the rest of the path: points along the TCP's remaining way
    ahead = samples[len(samples) // 2 : len(samples) * 3 // 4 : 5]
    blob = g.kin.tcp_m(ahead)
    g.holder.rebuild(np.vstack([pts, blob]), map_id="with-obstacle")
    worst = _run(g, len(samples) * 2)
    report = g.guard.report()
    assert report is not None and report.status is GuardStatus.STOPPED
    assert not np.allclose(g.arm.read_joints(), GOAL, atol=0.05)  # it did not get there
    assert worst >= 0.0  # never in contact
    assert any(kind == "guard_stop" for kind, _, _ in g.events)


def test_a_new_jog_replaces_the_trajectory_at_once() -> None:
    g = make_guarded(_map(), q0=HOME)
    samples = _plan(g, SCAN)
    g.loop.command_trajectory(samples)
    g.tick(20)
    g.jog(Mode.JOINT, (0, 0, 0, 0, 0), 1)
    assert not isinstance(g.loop.current_command(), TrajectoryCommand)
    g.tick(60)  # the watchdog brakes the zero jog: the arm stops short of the goal
    assert not np.any(g.loop.snapshot().setpoint_qd_rad_s)
    assert not np.allclose(g.arm.read_joints(), SCAN, atol=0.05)


def test_when_the_guard_slows_the_arm_it_stays_on_the_planned_path() -> None:
    g = make_guarded(None, q0=HOME)  # no map: the guard caps the speed at a quarter
    samples = _plan(g, SCAN)  # with no map: the scan pose's joint-space line
    g.guard.set_unmapped_line(HOME, SCAN)  # as the plan service hands it to the guard
    g.loop.command_trajectory(samples)
    off = 0.0
    for _ in range(len(samples) * 6):
        g.tick()
        q = g.loop.snapshot().setpoint_q_rad
        off = max(off, float(np.min(np.max(np.abs(samples - q), axis=1))))
        if g.loop.current_command() is None:
            break
    assert np.allclose(g.arm.read_joints(), SCAN, atol=2e-3)
    step = float(np.max(np.abs(np.diff(samples, axis=0))))
    assert off <= step + 1e-9  # never farther from the path than one sample step
