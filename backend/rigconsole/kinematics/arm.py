"""Forward kinematics, closed-form inverse kinematics and the task Jacobian of the 5-DOF arm.

Convention (the seed thesis's, HARDWARE.md §1.2): standard DH with theta_i = q_i and no joint
offsets. All joints at zero put the wrist centre at (a1 + a2 + a3, 0, d1) with the gripper
pointing straight down; positive shoulder or elbow angles move the arm downwards.

Task coordinates (xyz mode): TCP position in the base frame, tool *pitch* (elevation of the tool
axis above the horizontal plane: -pi/2 is straight down, 0 is horizontal outwards) and tool
*roll* (the wrist roll joint).  With psi = q2 + q3 + q4: pitch = -pi/2 - psi, roll = q5.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from rigconsole.config import ArmConfig
from rigconsole.kinematics.dh import chain, dh_transforms

F64 = NDArray[np.float64]
Elbow = Literal["up", "down"]


class IKError(ValueError):
    """No joint configuration reaches the requested tool pose."""


class UnreachableError(IKError):
    """The pose lies outside the arm's workspace."""


class JointLimitError(IKError):
    """A solution exists but a joint would leave its limits."""

    def __init__(self, joint: str, value_rad: float, lo: float, hi: float) -> None:
        super().__init__(
            f"joint {joint} would be {math.degrees(value_rad):.1f} deg, "
            f"outside [{math.degrees(lo):.1f}, {math.degrees(hi):.1f}] deg"
        )
        self.joint = joint
        self.value_rad = value_rad


@dataclass(frozen=True)
class ToolPose:
    position_m: tuple[float, float, float]
    pitch_rad: float
    roll_rad: float


class ArmKinematics:
    """Kinematics of the configured arm. Stateless; every method accepts batches where noted."""

    def __init__(self, arm: ArmConfig) -> None:
        self.a_m = np.array([link.a_m for link in arm.dh])
        self.alpha_rad = np.array([link.alpha_rad for link in arm.dh])
        self.d_m = np.array([link.d_m for link in arm.dh])
        self.q_min_rad = np.array([j.min_rad for j in arm.joints])
        self.q_max_rad = np.array([j.max_rad for j in arm.joints])
        self.joint_names = [j.name for j in arm.joints]
        self.n = len(arm.dh)

    # ---- forward -------------------------------------------------------------------------
    def frames(self, q_rad: F64) -> F64:
        """T_base_frame_i for i = 0..5 (0 = base, 5 = TCP): q (..., 5) -> (..., 6, 4, 4)."""
        q = np.asarray(q_rad, dtype=np.float64)
        return chain(dh_transforms(q, self.a_m, self.alpha_rad, self.d_m))

    def tcp_m(self, q_rad: F64) -> F64:
        """TCP position in the base frame, (..., 3)."""
        return self.frames(q_rad)[..., -1, :3, 3]

    def tool_pose(self, q_rad: F64) -> ToolPose:
        q = np.asarray(q_rad, dtype=np.float64)
        p = self.tcp_m(q)
        pitch = -math.pi / 2 - float(q[1] + q[2] + q[3])
        return ToolPose((float(p[0]), float(p[1]), float(p[2])), _wrap(pitch), float(q[4]))

    def task_jacobian(self, q_rad: F64) -> F64:
        """d(x, y, z, pitch, roll)/dq, (5, 5), for one configuration."""
        T = self.frames(q_rad)
        p_tcp = T[-1, :3, 3]
        J = np.zeros((5, self.n))
        z = T[: self.n, :3, 2]  # joint i turns about z of frame i - 1
        r = p_tcp - T[: self.n, :3, 3]
        J[0] = z[:, 1] * r[:, 2] - z[:, 2] * r[:, 1]
        J[1] = z[:, 2] * r[:, 0] - z[:, 0] * r[:, 2]
        J[2] = z[:, 0] * r[:, 1] - z[:, 1] * r[:, 0]
        J[3, 1:4] = -1.0
        J[4, 4] = 1.0
        return J

    # ---- limits --------------------------------------------------------------------------
    def within_limits(self, q_rad: F64) -> bool:
        q = np.asarray(q_rad)
        return bool(np.all(q >= self.q_min_rad) and np.all(q <= self.q_max_rad))

    def check_limits(self, q_rad: F64) -> None:
        for i, qi in enumerate(np.asarray(q_rad, dtype=np.float64)):
            lo, hi = float(self.q_min_rad[i]), float(self.q_max_rad[i])
            if not lo <= qi <= hi:
                raise JointLimitError(self.joint_names[i], float(qi), lo, hi)

    # ---- inverse -------------------------------------------------------------------------
    def ik(
        self,
        position_m: tuple[float, float, float] | F64,
        pitch_rad: float,
        roll_rad: float,
        *,
        elbow: Elbow = "up",
        base_flip: bool = False,
    ) -> F64:
        """One closed-form solution branch, without the joint-limit check.

        ``base_flip`` turns the base half a turn and reaches backwards over the shoulder.
        Raises UnreachableError outside the workspace.
        """
        x, y, z = (float(v) for v in position_m)
        a1, a2, a3 = float(self.a_m[0]), float(self.a_m[1]), float(self.a_m[2])
        d1, d5 = float(self.d_m[0]), float(self.d_m[4])
        rho = math.hypot(x, y)
        q1 = 0.0 if rho < 1e-09 and not base_flip else math.atan2(y, x)
        r = rho
        if base_flip:
            q1 = _wrap(q1 + math.pi)
            r = -rho
        # wrist centre in the arm plane (radial from the shoulder, vertical from the shoulder)
        u = r - a1 - d5 * math.cos(pitch_rad)
        v = z - d1 - d5 * math.sin(pitch_rad)
        c3 = (u * u + v * v - a2 * a2 - a3 * a3) / (2 * a2 * a3)
        if c3 > 1 + 1e-12 or c3 < -1 - 1e-12:
            raise UnreachableError(
                f"wrist centre {math.hypot(u, v) * 1000:.0f} mm from the shoulder; "
                f"reach is {abs(a2 - a3) * 1000:.0f}..{(a2 + a3) * 1000:.0f} mm"
            )
        c3 = min(1.0, max(-1.0, c3))
        q3 = math.acos(c3) if elbow == "up" else -math.acos(c3)
        # positive angles rotate downwards: elbow = a2 (cos q2, -sin q2)
        q2 = math.atan2(-v, u) - math.atan2(a3 * math.sin(q3), a2 + a3 * math.cos(q3))
        psi = -math.pi / 2 - pitch_rad
        q2 = _wrap(q2)
        # pick the turn of q4 nearest the middle of its range (its range may pass -pi)
        q4_mid = 0.5 * float(self.q_min_rad[3] + self.q_max_rad[3])
        q4 = q4_mid + _wrap(psi - q2 - q3 - q4_mid)
        return np.array([q1, q2, q3, q4, roll_rad])

    def ik_within_limits(
        self,
        position_m: tuple[float, float, float] | F64,
        pitch_rad: float,
        roll_rad: float,
        *,
        elbow: Elbow = "up",
        base_flip: bool = False,
    ) -> F64:
        q = self.ik(position_m, pitch_rad, roll_rad, elbow=elbow, base_flip=base_flip)
        self.check_limits(q)
        return q

    def ik_all(
        self, position_m: tuple[float, float, float] | F64, pitch_rad: float, roll_rad: float
    ) -> list[F64]:
        """Every solution branch inside the joint limits. Raises the most telling error if none."""
        found: list[F64] = []
        first_error: IKError | None = None
        for base_flip in (False, True):
            for elbow in ("up", "down"):
                try:
                    found.append(
                        self.ik_within_limits(
                            position_m, pitch_rad, roll_rad, elbow=elbow, base_flip=base_flip
                        )
                    )
                except JointLimitError as exc:
                    first_error = first_error if isinstance(first_error, JointLimitError) else exc
                except UnreachableError as exc:
                    first_error = first_error or exc
        if not found:
            assert first_error is not None
            raise first_error
        return found


def _wrap(angle_rad: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (angle_rad + math.pi) % (2 * math.pi) - math.pi
