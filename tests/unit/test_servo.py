"""The pure servo step and the loop around it, with an injected clock."""

from __future__ import annotations

import numpy as np
import pytest

from rigconsole.clock import ManualClock
from rigconsole.config import load_config
from rigconsole.control.commands import (
    GotoCommand,
    Mode,
    ServoStatus,
    StopCommand,
    VelocityCommand,
)
from rigconsole.control.loop import ServoLoop
from rigconsole.control.servo import ServoParams, ServoState, servo_step
from rigconsole.kinematics import ArmKinematics
from rigconsole.sim.arm import SimArm

CFG = load_config()
KIN = ArmKinematics(CFG.arm)
P = ServoParams.from_config(CFG.arm, CFG.servo)
SCAN = np.array(CFG.arm.named_poses["scan"])


def run(state: ServoState, command, ticks: int, speed: float = 1.0, t0: float = 0.0):
    out = []
    for i in range(ticks):
        res = servo_step(state, command, t0 + i * P.dt_s, speed, P, KIN)
        out.append(res)
        state = res.state
    return state, out


def vel(mode: Mode, v, until: float = 1e9, source: str = "api") -> VelocityCommand:
    return VelocityCommand(mode, tuple(v), 0.0, until, source)


def test_joint_jog_reaches_the_scaled_speed_within_the_acceleration_limit() -> None:
    state = ServoState(SCAN.copy(), np.zeros(5))
    end, steps = run(state, vel(Mode.JOINT, [0.5, 0, 0, 0, 0]), 100, speed=0.5)
    assert end.qd_rad_s[0] == pytest.approx(0.25 * P.v_max_rad_s[0])
    qds = np.array([s.state.qd_rad_s for s in steps])
    assert np.all(np.abs(np.diff(qds, axis=0)) <= P.a_max_rad_s2 * P.dt_s + 1e-12)
    assert np.all(end.qd_rad_s[1:] == 0)


def test_stale_teleop_command_decelerates_to_rest() -> None:
    state = ServoState(SCAN.copy(), np.array([0.6, 0, 0, 0, 0]))
    cmd = vel(Mode.JOINT, [1, 0, 0, 0, 0], until=0.0, source="teleop")
    end, steps = run(state, cmd, 30, t0=0.01)
    assert steps[0].state.status is ServoStatus.STALE
    assert np.all(end.qd_rad_s == 0)
    # braking from 0.6 rad/s at 4 rad/s^2 takes 0.15 s
    stopped_at = next(i for i, s in enumerate(steps) if not np.any(s.state.qd_rad_s))
    assert stopped_at * P.dt_s <= 0.15 + P.dt_s


def test_joints_never_pass_their_limits() -> None:
    q = SCAN.copy()
    q[1] = CFG.arm.joints[1].max_rad - 0.05
    state = ServoState(q, np.zeros(5))
    end, steps = run(state, vel(Mode.JOINT, [0, 1, 0, 0, 0]), 300)
    qs = np.array([s.state.q_rad for s in steps])
    assert np.all(qs[:, 1] <= CFG.arm.joints[1].max_rad + 1e-12)
    assert steps[-1].state.status is ServoStatus.AT_LIMIT
    assert end.qd_rad_s[1] == pytest.approx(0.0, abs=1e-9)


def test_xyz_jog_moves_the_tcp_along_base_x_with_pitch_and_roll_held() -> None:
    state = ServoState(SCAN.copy(), np.zeros(5))
    p0 = KIN.tool_pose(SCAN)
    end, _ = run(state, vel(Mode.XYZ, [0.5, 0, 0, 0, 0]), 80, speed=0.5)
    p1 = KIN.tool_pose(end.q_rad)
    d = np.subtract(p1.position_m, p0.position_m)
    assert d[0] > 0.02
    assert abs(d[1]) < 1e-3 and abs(d[2]) < 2e-3
    assert p1.pitch_rad == pytest.approx(p0.pitch_rad, abs=2e-3)
    assert p1.roll_rad == pytest.approx(p0.roll_rad, abs=1e-9)
    tcp_speed = np.linalg.norm(KIN.task_jacobian(end.q_rad)[:3] @ end.qd_rad_s)
    assert tcp_speed == pytest.approx(0.25 * CFG.arm.max_tcp_speed_m_s, rel=0.05)


def test_goto_reaches_the_goal_and_reports_done() -> None:
    state = ServoState(SCAN.copy(), np.zeros(5))
    goal = np.array(CFG.arm.named_poses["home"])
    end, steps = run(state, GotoCommand(goal, 0.0), 1500)
    assert any(s.command_done for s in steps)
    np.testing.assert_allclose(end.q_rad, goal, atol=1e-9)
    assert end.status is ServoStatus.IDLE


def test_stop_brakes_at_the_configured_deceleration() -> None:
    state = ServoState(SCAN.copy(), np.array([0.6, -0.6, 0.6, 0, 0]))
    end, steps = run(state, StopCommand(0.0), 40)
    assert not np.any(end.qd_rad_s)
    assert any(s.command_done for s in steps)


@pytest.fixture
def homed_loop() -> tuple[ServoLoop, ManualClock, SimArm]:
    clock = ManualClock()
    arm = SimArm(CFG.arm, clock)
    arm.initialize()
    arm.home()
    loop = ServoLoop(CFG.arm, CFG.servo, arm, KIN, clock)
    return loop, clock, arm


def test_loop_holds_and_reports_not_ready_before_homing() -> None:
    clock = ManualClock()
    arm = SimArm(CFG.arm, clock)
    loop = ServoLoop(CFG.arm, CFG.servo, arm, KIN, clock)
    loop.command_velocity(Mode.JOINT, (1, 0, 0, 0, 0), hold_s=1.0)
    q0 = arm.read_joints()
    for _ in range(20):
        clock.advance(P.dt_s)
        snap = loop.tick()
    assert snap.status is ServoStatus.NOT_READY
    np.testing.assert_array_equal(arm.read_joints(), q0)


def test_loop_jog_moves_the_simulated_arm_then_stops_when_the_jog_ends(homed_loop) -> None:
    loop, clock, arm = homed_loop
    loop.request_resync()
    q0 = arm.read_joints()
    seen = []
    loop.status_listeners.append(lambda old, new, src: seen.append(new))
    loop.command_velocity(Mode.JOINT, (0.5, 0, 0, 0, 0), hold_s=0.3)
    for _ in range(60):
        clock.advance(P.dt_s)
        snap = loop.tick()
    q1 = arm.read_joints()
    assert q1[0] - q0[0] > 0.02
    assert snap.status is ServoStatus.IDLE
    assert not np.any(snap.setpoint_qd_rad_s)
    # a timed REST jog ends as idle; the watchdog is for streamed teleop commands
    assert ServoStatus.STALE not in seen


def test_loop_teleop_watchdog_stops_the_arm_within_the_timeout_plus_braking(homed_loop) -> None:
    loop, clock, _arm = homed_loop
    loop.request_resync()
    seen = []
    loop.status_listeners.append(lambda old, new, src: seen.append(new))
    for _ in range(50):  # full speed
        loop.command_velocity(Mode.JOINT, (1, 0, 0, 0, 0), source="teleop")
        clock.advance(P.dt_s)
        loop.tick()
    t_last = clock.now()
    while np.any(loop.snapshot().setpoint_qd_rad_s):
        clock.advance(P.dt_s)
        loop.tick()
        assert clock.now() - t_last < 1.0
    stop_s = clock.now() - t_last
    assert ServoStatus.STALE in seen
    assert stop_s <= CFG.servo.command_timeout_s + 0.15 + 2 * P.dt_s
