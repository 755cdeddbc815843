"""Goals a plan can have, turned into candidate joint configurations.

- a named pose: from config (``home``, ``scan``) or saved by the operator (storage);
- a joint configuration (checked against the joint limits, naming the joint);
- a TCP position + tool pitch + roll: every inverse-kinematics branch inside the limits (base
  flipped or not, elbow up or down), and the roll's other turns (roll +- 2 pi is the same pose);
- optionally a PTU goal: pan/tilt, or "look at the TCP" at the goal configuration.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rigconsole.config import PtuMount
from rigconsole.kinematics.arm import ArmKinematics, IKError, JointLimitError
from rigconsole.kinematics.head import pose_base_head
from rigconsole.planning.errors import PlanRefused

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class Goal:
    """What the operator asked for. Exactly one of pose, q_rad, tcp_m is set."""

    pose: str | None = None
    q_rad: tuple[float, ...] | None = None
    tcp_m: tuple[float, float, float] | None = None
    pitch_rad: float = -math.pi / 2
    roll_rad: float = 0.0
    ptu_pan_rad: float | None = None
    ptu_tilt_rad: float | None = None
    look_at_tcp: bool = False

    @property
    def label(self) -> str:
        if self.pose is not None:
            return f"pose {self.pose!r}"
        if self.q_rad is not None:
            return "joint goal"
        return "TCP goal"

    def as_dict(self) -> dict[str, object]:
        return {
            k: (list(v) if isinstance(v, tuple) else v)
            for k, v in self.__dict__.items()
            if v is not None and v is not False
        }


PoseLookup = Callable[[str], "list[float] | None"]


def goal_candidates(
    goal: Goal, kin: ArmKinematics, poses: PoseLookup, known: list[str]
) -> list[F64]:
    """Joint configurations that achieve ``goal`` (all inside the joint limits).

    Raises PlanRefused: unknown pose (field pose), a joint outside its limits (naming it,
    field q_rad), a TCP goal out of reach or reachable only outside the limits (field tcp_m).
    """
    given = [x is not None for x in (goal.pose, goal.q_rad, goal.tcp_m)]
    if sum(given) != 1:
        raise PlanRefused("bad_goal", "give exactly one of pose, q_rad or tcp_m", field="pose")
    if goal.pose is not None:
        q = poses(goal.pose)
        if q is None:
            raise PlanRefused(
                "unknown_pose",
                f"unknown pose {goal.pose!r}; known: {', '.join(sorted(known))}",
                field="pose",
            )
        return [_within(kin, np.asarray(q, dtype=np.float64), "pose")]
    if goal.q_rad is not None:
        return [_within(kin, np.asarray(goal.q_rad, dtype=np.float64), "q_rad")]
    assert goal.tcp_m is not None
    try:
        branches = kin.ik_all(goal.tcp_m, goal.pitch_rad, goal.roll_rad)
    except JointLimitError as exc:
        raise PlanRefused(
            "outside_limits",
            f"the TCP goal needs {exc}",
            field="tcp_m",
            details={"joint": exc.joint},
        ) from exc
    except IKError as exc:
        raise PlanRefused(
            "out_of_reach", f"the TCP goal is out of reach: {exc}", field="tcp_m"
        ) from exc
    out: list[F64] = []
    for branch in branches:
        for turn in (0.0, 2 * math.pi, -2 * math.pi):
            alt = branch.copy()
            alt[4] += turn
            if kin.within_limits(alt):
                out.append(alt)
    return out


def _within(kin: ArmKinematics, q: F64, field: str) -> F64:
    if q.shape != (5,) or not np.all(np.isfinite(q)):
        raise PlanRefused("bad_goal", "a joint goal needs 5 finite values", field=field)
    try:
        kin.check_limits(q)
    except JointLimitError as exc:
        raise PlanRefused(
            "outside_limits",
            f"the goal is outside the joint limits: {exc}",
            field=field,
            details={"joint": exc.joint},
        ) from exc
    return q


def ptu_goal(
    goal: Goal,
    kin: ArmKinematics,
    q_goal_rad: F64,
    mount: PtuMount,
    limits_rad: tuple[float, float, float, float],
) -> tuple[float, float] | None:
    """Pan/tilt to command with the plan, or None. "Look at the TCP" aims the head's x axis at
    the TCP of the goal configuration, clamped to the PTU's limits."""
    pmin, pmax, tmin, tmax = limits_rad
    if goal.look_at_tcp:
        head0 = pose_base_head(kin, q_goal_rad, 0.0, 0.0, mount)
        tcp = kin.tcp_m(q_goal_rad)
        v = head0[:3, :3].T @ (tcp - head0[:3, 3])  # the TCP in the unpanned head frame
        pan = math.atan2(v[1], v[0])
        tilt = math.atan2(v[2], math.hypot(v[0], v[1]))
        return min(max(pan, pmin), pmax), min(max(tilt, tmin), tmax)
    if goal.ptu_pan_rad is None and goal.ptu_tilt_rad is None:
        return None
    pan = 0.0 if goal.ptu_pan_rad is None else goal.ptu_pan_rad
    tilt = 0.0 if goal.ptu_tilt_rad is None else goal.ptu_tilt_rad
    if not pmin <= pan <= pmax:
        raise PlanRefused(
            "outside_limits",
            f"ptu_pan_rad must be within [{pmin:.3f}, {pmax:.3f}]",
            field="ptu_pan_rad",
        )
    if not tmin <= tilt <= tmax:
        raise PlanRefused(
            "outside_limits",
            f"ptu_tilt_rad must be within [{tmin:.3f}, {tmax:.3f}]",
            field="ptu_tilt_rad",
        )
    return pan, tilt
