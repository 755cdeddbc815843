"""Joint radians <-> ER-4u motor encoder counts, from config (``[rig.arm.er4u]``).

Motors 1-3 drive base, shoulder and elbow directly. The wrist is a bevel-gear differential:
pitch is half the difference of motors 4 and 5, roll half their sum (HARDWARE.md §1.5, third
party's reading: SR ``ER4U_MODEL.md``), so in motor degrees A = roll + pitch, B = roll - pitch.
Each motor's count is ``home_offset + sign * counts_per_deg * (deg - deg_at_home)``: after
homing, the count at the home switch is the motor's ``home_offset_counts`` and the arm stands
at the named ``home`` pose. The gripper (motor 6) is linear in millimetres.
"""

from __future__ import annotations

import math

import numpy as np

from rigconsole.config import ArmConfig
from rigconsole.er4u_config import Er4uConfig
from rigconsole.hardware.protocols import F64

I64 = np.ndarray[tuple[int], np.dtype[np.int64]]


def wrist_motor_deg(pitch_deg: float, roll_deg: float) -> tuple[float, float]:
    """(motor A, motor B) angles of the wrist differential."""
    return roll_deg + pitch_deg, roll_deg - pitch_deg


def wrist_joint_deg(motor_a_deg: float, motor_b_deg: float) -> tuple[float, float]:
    """(pitch, roll) from the two wrist motors' angles: the inverse of :func:`wrist_motor_deg`."""
    return (motor_a_deg - motor_b_deg) / 2.0, (motor_a_deg + motor_b_deg) / 2.0


def motor_deg_from_q(q_rad: F64) -> F64:
    q_deg = np.degrees(np.asarray(q_rad, dtype=np.float64))
    a, b = wrist_motor_deg(float(q_deg[3]), float(q_deg[4]))
    return np.array([q_deg[0], q_deg[1], q_deg[2], a, b], dtype=np.float64)


def q_from_motor_deg(m_deg: F64) -> F64:
    pitch, roll = wrist_joint_deg(float(m_deg[3]), float(m_deg[4]))
    return np.asarray(np.radians([m_deg[0], m_deg[1], m_deg[2], pitch, roll]), dtype=np.float64)


class Er4uScaling:
    """Counts <-> radians for the five arm motors, and counts <-> metres for the gripper."""

    def __init__(self, arm: ArmConfig, er4u: Er4uConfig) -> None:
        self.cfg = er4u
        m = er4u.motors
        self.gain_counts_per_deg = np.array([mo.sign * mo.counts_per_deg for mo in m])
        self.home_counts = np.array([mo.home_offset_counts for mo in m], dtype=np.float64)
        self.home_motor_deg = motor_deg_from_q(np.asarray(arm.named_poses["home"], float))
        self.enc_min = np.array([mo.enc_min_counts for mo in m], dtype=np.int64)
        self.enc_max = np.array([mo.enc_max_counts for mo in m], dtype=np.int64)
        self.max_opening_m = arm.gripper.max_opening_m

    # ---- the arm -------------------------------------------------------------------------
    def counts_exact(self, q_rad: F64) -> F64:
        """Motor counts as floats (before rounding to the integers the wire carries)."""
        d_deg = motor_deg_from_q(q_rad) - self.home_motor_deg
        return self.home_counts + self.gain_counts_per_deg * d_deg

    def counts_from_q(self, q_rad: F64) -> I64:
        return np.rint(self.counts_exact(q_rad)).astype(np.int64)

    def q_from_counts(self, counts: F64 | I64) -> F64:
        c = np.asarray(counts, dtype=np.float64)[:5]
        m_deg = self.home_motor_deg + (c - self.home_counts) / self.gain_counts_per_deg
        return q_from_motor_deg(m_deg)

    def resolution_rad(self) -> F64:
        """The largest joint change one count of any motor can make (the wire's quantum)."""
        per_count_deg = 1.0 / np.abs(self.gain_counts_per_deg)
        wrist = (per_count_deg[3] + per_count_deg[4]) / 2.0
        return np.asarray(np.radians([*per_count_deg[:3], wrist, wrist]), dtype=np.float64)

    # ---- the gripper ---------------------------------------------------------------------
    def gripper_counts_from_m(self, opening_m: float) -> int:
        g = self.cfg.gripper
        opening_m = min(max(opening_m, 0.0), self.max_opening_m)
        return round(g.closed_counts + g.counts_per_mm * opening_m * 1000.0)

    def gripper_m_from_counts(self, counts: int | float) -> float:
        g = self.cfg.gripper
        return (float(counts) - g.closed_counts) / g.counts_per_mm / 1000.0

    def gripper_resolution_m(self) -> float:
        return 1.0 / self.cfg.gripper.counts_per_mm / 1000.0


def counts_per_deg_measured(delta_counts: float, delta_deg: float) -> float:
    """Counts per degree from a hand move (check-arm); inf for no motion."""
    return math.inf if delta_deg == 0 else abs(delta_counts / delta_deg)
