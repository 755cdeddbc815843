"""Forward/inverse kinematics of the configured arm."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rigconsole.config import load_config
from rigconsole.kinematics import ArmKinematics, JointLimitError, UnreachableError


@pytest.fixture(scope="module")
def kin() -> ArmKinematics:
    return ArmKinematics(load_config().arm)


def test_zero_joints_put_wrist_centre_and_tcp_where_the_seed_says(kin: ArmKinematics) -> None:
    T = kin.frames(np.zeros(5))
    np.testing.assert_allclose(T[4, :3, 3], [0.458, 0.0, 0.349], atol=1e-12)
    np.testing.assert_allclose(T[5, :3, 3], [0.458, 0.0, 0.204], atol=1e-12)
    # the gripper points straight down
    np.testing.assert_allclose(T[5, :3, 2], [0.0, 0.0, -1.0], atol=1e-12)
    assert kin.tool_pose(np.zeros(5)).pitch_rad == pytest.approx(-math.pi / 2)


def test_positive_shoulder_and_elbow_move_the_arm_down(kin: ArmKinematics) -> None:
    z0 = kin.tcp_m(np.zeros(5))[2]
    assert kin.tcp_m(np.array([0, 0.2, 0, 0, 0]))[2] < z0
    assert kin.tcp_m(np.array([0, 0, 0.2, 0, 0]))[2] < z0


def test_batched_fk_equals_one_by_one(kin: ArmKinematics) -> None:
    rng = np.random.default_rng(1)
    q = rng.uniform(kin.q_min_rad, kin.q_max_rad, size=(50, 5))
    batched = kin.frames(q)
    for i in range(50):
        np.testing.assert_allclose(batched[i], kin.frames(q[i]), atol=1e-14)


def _random_reachable(kin: ArmKinematics, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(kin.q_min_rad, kin.q_max_rad, size=(n, 5))


def test_ik_round_trips_fk_over_thousands_of_configurations(kin: ArmKinematics) -> None:
    qs = _random_reachable(kin, 3000, seed=7)
    worst_m = 0.0
    for q in qs:
        pose = kin.tool_pose(q)
        solutions = kin.ik_all(pose.position_m, pose.pitch_rad, pose.roll_rad)
        # every branch reaches the same tool pose
        for sol in solutions:
            p = kin.tool_pose(sol)
            worst_m = max(
                worst_m, float(np.max(np.abs(np.subtract(p.position_m, pose.position_m))))
            )
            assert math.isclose(
                math.remainder(p.pitch_rad - pose.pitch_rad, 2 * math.pi), 0, abs_tol=1e-9
            )
            assert p.roll_rad == pytest.approx(pose.roll_rad)
        # and one of them is the configuration we started from
        assert min(float(np.max(np.abs(s - q))) for s in solutions) < 1e-7
    assert worst_m < 1e-9


def test_ik_refuses_a_point_out_of_reach(kin: ArmKinematics) -> None:
    with pytest.raises(UnreachableError, match="reach"):
        kin.ik_all((1.5, 0.0, 0.3), -math.pi / 2, 0.0)


def test_ik_names_the_joint_that_would_leave_its_limits(kin: ArmKinematics) -> None:
    # straight behind the base: needs the base at 180 deg, outside +-132 deg; the flipped
    # branch reaches back over the shoulder, which the shoulder limit forbids
    with pytest.raises(JointLimitError) as info:
        kin.ik_all((-0.40, 0.0, 0.05), -math.pi / 2, 0.0)
    assert info.value.joint in kin.joint_names


def test_task_jacobian_matches_finite_differences(kin: ArmKinematics) -> None:
    rng = np.random.default_rng(3)
    for q in rng.uniform(kin.q_min_rad, kin.q_max_rad, size=(20, 5)):
        J = kin.task_jacobian(q)
        eps = 1e-7
        for i in range(5):
            dq = np.zeros(5)
            dq[i] = eps
            plus, minus = kin.tool_pose(q + dq), kin.tool_pose(q - dq)
            dp = (np.array(plus.position_m) - np.array(minus.position_m)) / (2 * eps)
            np.testing.assert_allclose(J[:3, i], dp, atol=1e-6)
            dpitch = math.remainder(plus.pitch_rad - minus.pitch_rad, 2 * math.pi) / (2 * eps)
            assert J[3, i] == pytest.approx(dpitch, abs=1e-6)


def test_named_poses_are_inside_the_joint_limits(kin: ArmKinematics) -> None:
    cfg = load_config()
    for q in cfg.arm.named_poses.values():
        kin.check_limits(np.array(q))
    home = kin.tool_pose(np.array(cfg.arm.named_poses["home"]))
    np.testing.assert_allclose(home.position_m, [0.1693, 0.0, 0.5043], atol=1e-4)
