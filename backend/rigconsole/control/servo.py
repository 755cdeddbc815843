"""The pure servo step: newest command + current setpoint state -> next setpoint.

No I/O, no clock reads: time comes in as ``now_s``. The loop (loop.py) owns timing.

Per tick:
1. the command becomes a desired joint velocity (joint mode directly; xyz mode through the task
   Jacobian with damped least squares; goto as a straight joint-space move with braking);
   an expired command means "decelerate to zero" (the watchdog);
2. braking distance to each joint limit bounds the speed towards it;
3. acceleration limits bound the change of velocity;
4. the collision guard (a later stage, see ``guard``) may scale the step down or stop it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from rigconsole.config import ArmConfig, ServoConfig
from rigconsole.control.commands import (
    R_LINK5_TOOL,
    Command,
    GotoCommand,
    JogFrame,
    Mode,
    ServoStatus,
    StopCommand,
    TrajectoryCommand,
    VelocityCommand,
)
from rigconsole.hardware.protocols import F64
from rigconsole.kinematics.arm import ArmKinematics

# damping of the xyz-mode least-squares solve; grows as the arm nears a singularity
_DLS_LAMBDA_MAX = 0.05
_DLS_SIGMA_SAFE = 0.05


@dataclass(frozen=True)
class ServoParams:
    dt_s: float
    q_min_rad: F64
    q_max_rad: F64
    v_max_rad_s: F64
    a_max_rad_s2: F64
    max_tcp_speed_m_s: float
    max_tool_rate_rad_s: float
    goto_tolerance_rad: float

    @classmethod
    def from_config(cls, arm: ArmConfig, servo: ServoConfig) -> ServoParams:
        return cls(
            dt_s=1.0 / servo.rate_hz,
            q_min_rad=np.array([j.min_rad for j in arm.joints]),
            q_max_rad=np.array([j.max_rad for j in arm.joints]),
            v_max_rad_s=np.array([j.max_speed_rad_s for j in arm.joints]),
            a_max_rad_s2=np.array([j.max_accel_rad_s2 for j in arm.joints])
            * servo.stop_decel_fraction,
            max_tcp_speed_m_s=arm.max_tcp_speed_m_s,
            max_tool_rate_rad_s=arm.max_tool_rate_rad_s,
            goto_tolerance_rad=servo.goto_tolerance_rad,
        )


@dataclass(frozen=True)
class ServoState:
    q_rad: F64  # the setpoint position
    qd_rad_s: F64  # the setpoint velocity
    status: ServoStatus = ServoStatus.IDLE


@dataclass(frozen=True)
class StepResult:
    state: ServoState
    qd_desired_rad_s: F64
    command_done: bool  # a goto reached its goal, or a stop came to rest


class Guard(Protocol):
    """guard(state, proposal, qd_desired, params) -> the next setpoint state, possibly slowed
    or braking (see control/guard.py). It may re-propose from a scaled qd_desired with
    `propose`. ``reset`` forgets its memory (the arm was re-homed or placed elsewhere)."""

    def __call__(
        self, state: ServoState, proposal: ServoState, qd_desired: F64, p: ServoParams
    ) -> ServoState: ...

    def reset(self) -> None: ...


def desired_velocity(
    command: Command | None,
    q_rad: F64,
    now_s: float,
    speed_fraction: float,
    p: ServoParams,
    kin: ArmKinematics,
) -> tuple[F64, ServoStatus]:
    """The joint velocity the command asks for, before limits."""
    zero = np.zeros_like(q_rad)
    if command is None:
        return zero, ServoStatus.IDLE
    if isinstance(command, StopCommand):
        return zero, ServoStatus.STOPPING
    if isinstance(command, GotoCommand):
        return _goto_velocity(command.q_goal_rad, q_rad, speed_fraction, p), ServoStatus.GOTO
    if isinstance(command, TrajectoryCommand):
        return _trajectory_velocity(command, q_rad, now_s, p), ServoStatus.PLAN
    if now_s > command.expires_at_s:
        status = ServoStatus.STALE if command.source == "teleop" else ServoStatus.IDLE
        return zero, status
    v = np.asarray(command.velocity, dtype=np.float64)
    if command.mode is Mode.JOINT:
        return v * speed_fraction * p.v_max_rad_s, ServoStatus.MOVING
    v = np.concatenate([jog_rotation_base(command, q_rad, kin) @ v[:3], v[3:]])
    return _xyz_velocity(v, q_rad, speed_fraction, p, kin)


def jog_rotation_base(command: VelocityCommand, q_rad: F64, kin: ArmKinematics) -> F64:
    """R_base_frame (3, 3) of an xyz jog's frame at the arm's configuration now (control/
    commands.py JogFrame): the base frame fixed, the tool and camera frames moving with the arm,
    so "forward" keeps meaning the gripper's approach or the cameras' view while it turns."""
    if command.frame is JogFrame.BASE:
        return np.eye(3)
    T = kin.frames(q_rad)
    if command.frame is JogFrame.TOOL:
        R_tool: F64 = T[5, :3, :3] @ R_LINK5_TOOL
        return R_tool
    assert command.R_link3_camera is not None  # checked when the command was made
    R_camera: F64 = T[3, :3, :3] @ command.R_link3_camera
    return R_camera


def _xyz_velocity(
    v: F64, q_rad: F64, speed_fraction: float, p: ServoParams, kin: ArmKinematics
) -> tuple[F64, ServoStatus]:
    """``v``: x, y, z in the base frame and the tool's pitch and roll, fractions."""
    task = (
        np.concatenate([v[:3] * p.max_tcp_speed_m_s, v[3:] * p.max_tool_rate_rad_s])
        * speed_fraction
    )
    qd, lam = _dls(kin, q_rad, task)
    # midpoint rule: the Jacobian half a tick ahead keeps straight lines straight
    qd, lam = _dls(kin, q_rad + 0.5 * p.dt_s * qd, task)
    status = ServoStatus.MOVING if lam == 0.0 else ServoStatus.IK_LIMIT
    # keep the Cartesian direction: scale every joint together
    ratio = float(np.max(np.abs(qd) / p.v_max_rad_s))
    if ratio > 1.0:
        qd = qd / ratio
        status = ServoStatus.IK_LIMIT
    return qd, status


def _dls(kin: ArmKinematics, q_rad: F64, task: F64) -> tuple[F64, float]:
    """Damped least squares: qd = J^T (J J^T + lambda^2 I)^-1 task; lambda > 0 only near a
    singularity (smallest singular value below _DLS_SIGMA_SAFE)."""
    J = kin.task_jacobian(q_rad)
    sigma_min = float(np.linalg.svd(J, compute_uv=False)[-1])
    lam = 0.0
    if sigma_min < _DLS_SIGMA_SAFE:
        lam = _DLS_LAMBDA_MAX * (1 - sigma_min / _DLS_SIGMA_SAFE)
    qd = J.T @ np.linalg.solve(J @ J.T + lam * lam * np.eye(5), task)
    return qd, lam


def _goto_velocity(q_goal: F64, q_rad: F64, speed_fraction: float, p: ServoParams) -> F64:
    err = np.asarray(q_goal, dtype=np.float64) - q_rad
    v_cap = p.v_max_rad_s * speed_fraction
    t_needed = float(np.max(np.abs(err) / v_cap))
    if t_needed < 1e-9:
        return np.zeros_like(q_rad)
    v = err / t_needed  # every joint arrives together: a straight line in joint space
    brake = np.sqrt(2 * p.a_max_rad_s2 * np.abs(err))
    speed = np.abs(v)
    scale = float(np.min(np.where(speed > 1e-12, brake / np.maximum(speed, 1e-12), np.inf)))
    return v * min(1.0, scale)


def trajectory_index(command: TrajectoryCommand, q_rad: F64, now_s: float, dt_s: float) -> int:
    """The sample nearest the setpoint, among those the schedule has reached (the latest on a
    tie, so a path that passes the same configuration twice moves on)."""
    samples = command.q_rad
    due = int((now_s - command.issued_at_s) / dt_s) + 2
    window = samples[: max(1, min(len(samples), due))]
    d = np.max(np.abs(window - q_rad), axis=1)
    return int(len(window) - 1 - np.argmin(d[::-1]))


def _trajectory_velocity(
    command: TrajectoryCommand, q_rad: F64, now_s: float, p: ServoParams
) -> F64:
    """Aim at the sample after the nearest one: on schedule this reproduces the planned
    trajectory tick by tick; slowed (by the guard) it resumes along the path, never across."""
    k = trajectory_index(command, q_rad, now_s, p.dt_s)
    target = np.asarray(command.q_rad[min(k + 1, len(command.q_rad) - 1)], dtype=np.float64)
    v: F64 = (target - q_rad) / p.dt_s
    ratio = float(np.max(np.abs(v) / p.v_max_rad_s))
    return v / ratio if ratio > 1.0 else v


def limit_velocity(qd_desired: F64, state: ServoState, p: ServoParams) -> tuple[F64, bool]:
    """Apply joint-limit braking and the acceleration limit. Returns (qd_next, at_limit)."""
    q, qd = state.q_rad, state.qd_rad_s
    a = p.a_max_rad_s2
    up = np.sqrt(2 * a * np.maximum(p.q_max_rad - q, 0.0))
    down = -np.sqrt(2 * a * np.maximum(q - p.q_min_rad, 0.0))
    qd_lim = np.clip(qd_desired, down, up)
    at_limit = bool(np.any(np.abs(qd_lim - qd_desired) > 1e-6))
    # one scale for the whole change of velocity keeps the motion's direction (a Cartesian
    # line stays a line while accelerating, and a stop brakes along the path it was on)
    dv = qd_lim - qd
    ratio = float(np.max(np.abs(dv) / (a * p.dt_s)))
    if ratio > 1.0:
        dv = dv / ratio
    return qd + dv, at_limit


def propose(state: ServoState, qd_desired: F64, p: ServoParams) -> tuple[ServoState, bool]:
    """The next setpoint towards ``qd_desired`` under the joint and acceleration limits.

    Returns (next state with status MOVING, whether a joint limit held the motion back).
    At rest and asked to stay at rest the limits change nothing but the clip into the joint
    range, so that case skips the arithmetic (an idle loop's most common tick);
    ``propose_general`` is the same computation without the shortcut.
    """
    if not (qd_desired.any() or state.qd_rad_s.any()):
        q_next = np.clip(state.q_rad, p.q_min_rad, p.q_max_rad)
        return ServoState(q_next, (q_next - state.q_rad) / p.dt_s, ServoStatus.MOVING), False
    return propose_general(state, qd_desired, p)


def propose_general(state: ServoState, qd_desired: F64, p: ServoParams) -> tuple[ServoState, bool]:
    qd_next, at_limit = limit_velocity(qd_desired, state, p)
    q_next = np.clip(state.q_rad + qd_next * p.dt_s, p.q_min_rad, p.q_max_rad)
    qd_next = (q_next - state.q_rad) / p.dt_s
    return ServoState(q_next, qd_next, ServoStatus.MOVING), at_limit


def servo_step(
    state: ServoState,
    command: Command | None,
    now_s: float,
    speed_fraction: float,
    p: ServoParams,
    kin: ArmKinematics,
    guard: Guard | None = None,
) -> StepResult:
    """One control tick. Pure: the same inputs give the same output."""
    qd_des, status = desired_velocity(command, state.q_rad, now_s, speed_fraction, p, kin)
    prop, at_limit = propose(state, qd_des, p)
    q_next, qd_next = prop.q_rad, prop.qd_rad_s
    if at_limit and status in (ServoStatus.MOVING, ServoStatus.IK_LIMIT):
        status = ServoStatus.AT_LIMIT
    done = False
    if isinstance(command, GotoCommand | TrajectoryCommand):
        err = np.max(np.abs(np.asarray(command.q_goal_rad) - q_next))
        if err < p.goto_tolerance_rad and np.max(np.abs(qd_next)) < 0.05:
            q_next, qd_next = np.asarray(command.q_goal_rad, dtype=np.float64).copy(), qd_next * 0
            status, done = ServoStatus.IDLE, True
    elif isinstance(command, StopCommand) and not np.any(np.abs(qd_next) > 1e-9):
        status, done = ServoStatus.IDLE, True
    nxt = ServoState(q_next, qd_next, status)
    if guard is not None:
        guarded = guard(state, nxt, qd_des, p)
        if guarded is not nxt:
            done = done and bool(np.array_equal(guarded.q_rad, q_next))
        nxt = guarded
    return StepResult(nxt, qd_des, done)
