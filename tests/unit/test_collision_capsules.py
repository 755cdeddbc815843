"""The capsule model on the DH chain, exact segment distances and self-clearance."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rigconsole.collision import CapsuleModel, point_segment_distance, segment_segment_distance
from rigconsole.config import ArmConfig, load_config
from rigconsole.kinematics import ArmKinematics


@pytest.fixture(scope="module")
def arm() -> ArmConfig:
    return load_config().arm


@pytest.fixture(scope="module")
def kin(arm: ArmConfig) -> ArmKinematics:
    return ArmKinematics(arm)


@pytest.fixture(scope="module")
def model(arm: ArmConfig, kin: ArmKinematics) -> CapsuleModel:
    return CapsuleModel(arm, kin)


# ---- the model -------------------------------------------------------------------------------
def test_arrays_follow_the_config(arm: ArmConfig, model: CapsuleModel) -> None:
    assert model.names == tuple(c.name for c in arm.capsules)
    assert model.radius_m.shape == (len(arm.capsules),)
    np.testing.assert_array_equal(model.radius_m, [c.radius_m for c in arm.capsules])
    np.testing.assert_array_equal(model.world_mask, [c.world_check for c in arm.capsules])
    assert not model.world_mask[model.index("base")]


def test_self_pairs_are_every_capsule_of_one_group_against_the_other(
    arm: ArmConfig, model: CapsuleModel
) -> None:
    expected = set()
    for group_a, group_b in arm.self_collision_groups:
        for i, ci in enumerate(arm.capsules):
            for j, cj in enumerate(arm.capsules):
                if ci.group == group_a and cj.group == group_b:
                    expected.add((min(i, j), max(i, j)))
    got = {(int(i), int(j)) for i, j in model.self_pairs}
    assert got == expected
    assert len(got) == len(model.self_pairs)  # no duplicates


def test_segments_at_zero_put_the_fingers_around_the_tcp(
    arm: ArmConfig, kin: ArmKinematics, model: CapsuleModel
) -> None:
    tcp = kin.tcp_m(np.zeros(5))
    np.testing.assert_allclose(tcp, [0.458, 0.0, 0.204], atol=1e-9)
    p0, p1 = model.segments(np.zeros(5))
    a, b = model.index("finger_a"), model.index("finger_b")
    half_gap = abs(arm.capsules[a].p1_m[1])
    # fingertips (p1, at the TCP's z) either side of the TCP along the jaw axis
    np.testing.assert_allclose(0.5 * (p1[a] + p1[b]), tcp, atol=1e-9)
    assert np.linalg.norm(p1[a] - p1[b]) == pytest.approx(2 * half_gap, abs=1e-9)
    # the gripper points straight down at q = 0: the finger roots are above the tips
    length = np.linalg.norm(np.subtract(arm.capsules[a].p1_m, arm.capsules[a].p0_m))
    np.testing.assert_allclose(p0[a] - p1[a], [0.0, 0.0, length], atol=1e-9)


def test_segments_at_zero_base_and_upper_arm(model: CapsuleModel) -> None:
    p0, p1 = model.segments(np.zeros(5))
    base = model.index("base")
    np.testing.assert_allclose(p0[base], [0.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(p1[base], [0.0, 0.0, 0.10], atol=1e-12)
    # the two upper-arm capsules run from the shoulder to the elbow, either side of the plane
    a, b = model.index("upper_arm_a"), model.index("upper_arm_b")
    np.testing.assert_allclose(0.5 * (p0[a] + p0[b]), [0.016, 0.0, 0.349], atol=1e-9)
    np.testing.assert_allclose(0.5 * (p1[a] + p1[b]), [0.237, 0.0, 0.349], atol=1e-9)


def test_segments_are_batched(kin: ArmKinematics, model: CapsuleModel) -> None:
    rng = np.random.default_rng(3)
    q = rng.uniform(kin.q_min_rad, kin.q_max_rad, (4, 3, 5))
    p0, p1 = model.segments(q)
    assert p0.shape == p1.shape == (4, 3, model.n_capsules, 3)
    one0, one1 = model.segments(q[2, 1])
    np.testing.assert_allclose(p0[2, 1], one0, atol=1e-15)
    np.testing.assert_allclose(p1[2, 1], one1, atol=1e-15)


def test_capsule_lengths_do_not_change_with_configuration(
    arm: ArmConfig, kin: ArmKinematics, model: CapsuleModel
) -> None:
    q = np.random.default_rng(4).uniform(kin.q_min_rad, kin.q_max_rad, (50, 5))
    p0, p1 = model.segments(q)
    local = np.linalg.norm(model.p1_link_m - model.p0_link_m, axis=-1)
    np.testing.assert_allclose(
        np.linalg.norm(p1 - p0, axis=-1), np.broadcast_to(local, (50, model.n_capsules))
    )


# ---- exact distances -------------------------------------------------------------------------
def _sampled_segment_distance(
    a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray
) -> float:
    """Upper bound from 2001 points along a (exact distance to b): within |a1 - a0| / 4000."""
    u = np.linspace(0.0, 1.0, 2001)[:, None]
    return float(point_segment_distance(a0 + u * (a1 - a0), b0, b1).min())


coords = st.floats(-1.0, 1.0, allow_nan=False, width=64)
vec = st.tuples(coords, coords, coords).map(np.array)


@settings(max_examples=300, derandomize=True, deadline=None)
@given(vec, vec, vec, vec)
def test_segment_segment_distance_matches_dense_sampling(
    a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray
) -> None:
    exact = float(segment_segment_distance(a0, a1, b0, b1))
    sampled = _sampled_segment_distance(a0, a1, b0, b1)
    assert exact <= sampled + 1e-12
    assert sampled - exact <= np.linalg.norm(a1 - a0) / 4000 + 1e-12
    assert exact == pytest.approx(float(segment_segment_distance(b0, b1, a0, a1)), abs=1e-12)


def test_segment_segment_distance_special_cases() -> None:
    o, x, y, z = np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 0, 1.0])
    # crossing: 0; skew and perpendicular: the gap; parallel overlapping: the offset
    assert segment_segment_distance(-x, x, -y, y) == pytest.approx(0.0, abs=1e-15)
    assert segment_segment_distance(-x, x, -y + z, y + z) == pytest.approx(1.0)
    assert segment_segment_distance(o, x, 0.5 * y, x + 0.5 * y) == pytest.approx(0.5)
    # parallel, disjoint along the axis: end to end
    assert segment_segment_distance(o, x, 3 * x + y, 4 * x + y) == pytest.approx(np.sqrt(5.0))
    # point-like segments (the PTU sphere)
    assert segment_segment_distance(o, o, 2 * z, 2 * z) == pytest.approx(2.0)
    assert segment_segment_distance(z, z, -x, x) == pytest.approx(1.0)


def test_segment_segment_distance_is_vectorized() -> None:
    rng = np.random.default_rng(5)
    a0, a1, b0, b1 = rng.uniform(-1, 1, (4, 7, 5, 3))
    d = segment_segment_distance(a0, a1, b0, b1)
    assert d.shape == (7, 5)
    assert d[3, 2] == pytest.approx(
        float(segment_segment_distance(a0[3, 2], a1[3, 2], b0[3, 2], b1[3, 2]))
    )


def test_point_segment_distance_matches_dense_sampling() -> None:
    rng = np.random.default_rng(6)
    u = np.linspace(0.0, 1.0, 20001)[:, None]
    for _ in range(200):
        p, a, b = rng.uniform(-1, 1, (3, 3))
        sampled = np.linalg.norm(a + u * (b - a) - p, axis=-1).min()
        exact = float(point_segment_distance(p, a, b))
        assert exact <= sampled + 1e-12
        assert sampled - exact <= np.linalg.norm(b - a) / 40000 + 1e-12


# ---- self-clearance --------------------------------------------------------------------------
def test_self_clearance_is_the_minimum_over_the_pairs(
    kin: ArmKinematics, model: CapsuleModel
) -> None:
    q = np.random.default_rng(7).uniform(kin.q_min_rad, kin.q_max_rad, (300, 5))
    p0, p1 = model.segments(q)
    clear, pair = model.self_clearance(p0, p1)
    assert clear.shape == pair.shape == (300,)
    for k in range(300):
        each = [
            float(segment_segment_distance(p0[k, i], p1[k, i], p0[k, j], p1[k, j]))
            - model.radius_m[i]
            - model.radius_m[j]
            for i, j in model.self_pairs
        ]
        assert clear[k] == pytest.approx(min(each), abs=1e-12)
        assert each[pair[k]] == pytest.approx(clear[k], abs=1e-12)
    assert (clear < 0).any() and (clear > 0).any()  # both kinds of configuration occur


def test_self_clearance_without_pairs_is_infinite(arm: ArmConfig, kin: ArmKinematics) -> None:
    lone = CapsuleModel(arm.model_copy(update={"self_collision_groups": []}), kin)
    p0, p1 = lone.segments(np.zeros((2, 5)))
    clear, pair = lone.self_clearance(p0, p1)
    assert np.isinf(clear).all() and (pair == -1).all()
