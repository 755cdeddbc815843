"""The compiled self-clearance equals the numpy reference."""

from __future__ import annotations

import numpy as np

from rigconsole.collision import CapsuleModel
from rigconsole.collision.self_fast import self_clearance_batch
from rigconsole.config import load_config
from rigconsole.kinematics import ArmKinematics


def test_compiled_self_clearance_equals_the_numpy_reference() -> None:
    cfg = load_config()
    kin = ArmKinematics(cfg.arm)
    caps = CapsuleModel(cfg.arm, kin)
    rng = np.random.default_rng(5)
    q = rng.uniform(kin.q_min_rad, kin.q_max_rad, size=(3000, 5))
    p0, p1 = caps.segments(q)
    ref_c, ref_k = caps.self_clearance(p0, p1)
    fast_c, fast_k = self_clearance_batch(p0, p1, caps.radius_m, caps.self_pairs)
    np.testing.assert_allclose(fast_c, ref_c, atol=1e-12)
    # the reported pair is one that has the minimum (symmetric fingers tie)
    from rigconsole.collision import segment_segment_distance

    i, j = caps.self_pairs[fast_k, 0], caps.self_pairs[fast_k, 1]
    s = np.arange(len(q))
    at_pair = segment_segment_distance(p0[s, i], p1[s, i], p0[s, j], p1[s, j])
    at_pair -= caps.radius_m[i] + caps.radius_m[j]
    np.testing.assert_allclose(at_pair, ref_c, atol=1e-12)
    assert ref_k.shape == fast_k.shape


def test_degenerate_and_parallel_segments_agree_with_the_reference() -> None:
    rng = np.random.default_rng(6)
    n = 2000
    a0 = rng.normal(size=(n, 3))
    a1 = a0 + rng.normal(size=(n, 3)) * (rng.random((n, 1)) < 0.8)  # some are points
    b0 = rng.normal(size=(n, 3))
    b1 = np.where(rng.random((n, 1)) < 0.3, b0 + (a1 - a0), b0 + rng.normal(size=(n, 3)))
    p0 = np.stack([a0, b0], axis=1)
    p1 = np.stack([a1, b1], axis=1)
    from rigconsole.collision import segment_segment_distance

    fast, _ = self_clearance_batch(p0, p1, np.zeros(2), np.array([[0, 1]]))
    np.testing.assert_allclose(fast, segment_segment_distance(a0, a1, b0, b1), atol=1e-12)
