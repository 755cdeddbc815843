"""Counts <-> radians for the ER-4u from config: every joint round-trips within one count, the
wrist is a differential (pitch = half the difference of motors 4/5, roll half their sum), the
named home pose is the homing offsets, and the gripper is linear in millimetres."""

from __future__ import annotations

import numpy as np
import pytest

from rigconsole.config import load_config
from rigconsole.hardware.er4u_units import (
    Er4uScaling,
    motor_deg_from_q,
    q_from_motor_deg,
    wrist_joint_deg,
    wrist_motor_deg,
)

CFG = load_config()
SCALING = Er4uScaling(CFG.arm, CFG.rig.arm.er4u)
LIMITS = [(j.min_rad, j.max_rad) for j in CFG.arm.joints]


@pytest.mark.parametrize("joint", range(5))
def test_every_joint_round_trips_through_counts_within_one_count(joint: int) -> None:
    rng = np.random.default_rng(joint)
    resolution = SCALING.resolution_rad()
    for _ in range(200):
        q = np.array([rng.uniform(lo, hi) for lo, hi in LIMITS])
        q_back = SCALING.q_from_counts(SCALING.counts_from_q(q))
        assert abs(q_back[joint] - q[joint]) <= resolution[joint] * 0.5 + 1e-12
        # and counts -> q -> counts is exact
        c = SCALING.counts_from_q(q)
        assert np.array_equal(SCALING.counts_from_q(SCALING.q_from_counts(c)), c)


def test_the_home_pose_reads_the_homing_offsets() -> None:
    home = np.array(CFG.arm.named_poses["home"])
    offsets = [m.home_offset_counts for m in CFG.rig.arm.er4u.motors]
    assert SCALING.counts_from_q(home).tolist() == offsets


def test_one_joint_moves_only_its_own_motor_except_the_wrist() -> None:
    home = np.array(CFG.arm.named_poses["home"])
    base = SCALING.counts_exact(home)
    for joint in range(3):
        q = home.copy()
        q[joint] += np.radians(1.0)
        delta = SCALING.counts_exact(q) - base
        motor = CFG.rig.arm.er4u.motors[joint]
        expected = np.zeros(5)
        expected[joint] = motor.sign * motor.counts_per_deg
        assert np.allclose(delta, expected)


def test_wrist_pitch_turns_the_motors_opposite_and_roll_the_same_way() -> None:
    home = np.array(CFG.arm.named_poses["home"])
    base = SCALING.counts_exact(home)
    pitch = home.copy()
    pitch[3] += np.radians(2.0)
    d_pitch = SCALING.counts_exact(pitch) - base
    roll = home.copy()
    roll[4] += np.radians(2.0)
    d_roll = SCALING.counts_exact(roll) - base
    cpd = CFG.rig.arm.er4u.motors[3].counts_per_deg
    assert d_pitch[3] == pytest.approx(2 * cpd) and d_pitch[4] == pytest.approx(-2 * cpd)
    assert d_roll[3] == pytest.approx(2 * cpd) and d_roll[4] == pytest.approx(2 * cpd)
    assert np.allclose(d_pitch[:3], 0) and np.allclose(d_roll[:3], 0)


def test_wrist_differential_is_its_own_inverse() -> None:
    rng = np.random.default_rng(7)
    for _ in range(100):
        p, r = rng.uniform(-200, 200, size=2)
        assert wrist_joint_deg(*wrist_motor_deg(p, r)) == pytest.approx((p, r))
        q = rng.uniform(-3, 3, size=5)
        assert np.allclose(q_from_motor_deg(motor_deg_from_q(q)), q)


def test_gripper_millimetres_round_trip_and_clamp() -> None:
    for mm in (0.0, 12.3, 35.0, 70.0):
        c = SCALING.gripper_counts_from_m(mm / 1000)
        assert abs(SCALING.gripper_m_from_counts(c) - mm / 1000) <= SCALING.gripper_resolution_m()
    assert SCALING.gripper_counts_from_m(0.070) == 5000  # RangeEnc 5000 for RangeMM 70
    assert SCALING.gripper_counts_from_m(0.2) == SCALING.gripper_counts_from_m(0.070)
    assert SCALING.gripper_counts_from_m(-1.0) == CFG.rig.arm.er4u.gripper.closed_counts
