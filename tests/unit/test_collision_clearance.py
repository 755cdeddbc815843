"""The fast clearance queries equal the brute-force reference; the world holder swaps safely."""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rigconsole.collision import (
    CapsuleModel,
    ClearanceResult,
    CollisionWorld,
    WorldHolder,
    WorldSettings,
    clearance_brute,
    point_segment_distance,
    warmup,
)
from rigconsole.collision import clearance as kernels
from rigconsole.config import load_config
from rigconsole.kinematics import ArmKinematics

TOL_M = 1e-9
F64 = np.ndarray


@pytest.fixture(scope="module", autouse=True)
def _compiled() -> None:
    warmup()


@pytest.fixture(scope="module")
def kin() -> ArmKinematics:
    return ArmKinematics(load_config().arm)


@pytest.fixture(scope="module")
def model(kin: ArmKinematics) -> CapsuleModel:
    return CapsuleModel(load_config().arm, kin)


def assert_same(fast: ClearanceResult, ref: ClearanceResult, p0: F64, p1: F64, r: F64) -> None:
    """Equal to float precision; the reported capsule and point really give the clearance."""
    assert fast.beyond_horizon == ref.beyond_horizon
    assert np.array_equal(np.isinf(fast.per_capsule_m), np.isinf(ref.per_capsule_m))
    finite = np.isfinite(ref.per_capsule_m)
    np.testing.assert_allclose(fast.per_capsule_m[finite], ref.per_capsule_m[finite], atol=TOL_M)
    if math.isinf(ref.clearance_m):
        assert fast.clearance_m == ref.clearance_m
    else:
        assert fast.clearance_m == pytest.approx(ref.clearance_m, abs=TOL_M)
    assert (fast.capsule_index < 0) == (ref.capsule_index < 0)
    if fast.capsule_index >= 0:
        c = fast.capsule_index
        assert fast.per_capsule_m[c] == pytest.approx(fast.clearance_m, abs=TOL_M)
        assert fast.point_m is not None
        if fast.obstacle == "point":
            got = float(point_segment_distance(fast.point_m, p0[c], p1[c])) - r[c]
            assert got == pytest.approx(fast.clearance_m, abs=TOL_M)
    else:
        assert fast.point_m is None and fast.obstacle == "none"


def _cloud(rng: np.random.Generator, p0: F64, p1: F64, r: F64, n: int) -> F64:
    """Uniform points in the arm's space plus points around (and inside) the capsules."""
    n_near = n // 2
    uniform = rng.uniform([-0.7, -0.7, -0.1], [0.7, 0.7, 0.9], (n - n_near, 3))
    c = rng.integers(0, len(r), n_near)
    t = rng.uniform(0, 1, (n_near, 1))
    offset = rng.normal(size=(n_near, 3))
    offset *= (r[c] * rng.uniform(0.5, 2.5, n_near) / np.linalg.norm(offset, axis=1))[:, None]
    near = p0[c] + t * (p1[c] - p0[c]) + offset
    return np.concatenate([uniform, near])


def _check_world(world: CollisionWorld, p0: F64, p1: F64, r: F64, mask: F64) -> None:
    for horizon in (world.horizon_m, 0.03, math.inf):
        fast = world.clearance(p0, p1, r, mask, horizon_m=horizon)
        ref = world.clearance_brute(p0, p1, r, mask, horizon_m=horizon)
        assert_same(fast, ref, p0, p1, r)


# ---- exactness -------------------------------------------------------------------------------
def test_fast_clearance_equals_brute_on_random_worlds(
    kin: ArmKinematics, model: CapsuleModel
) -> None:
    rng = np.random.default_rng(11)
    r, mask = model.radius_m, model.world_mask
    negative = 0
    for trial in range(100):
        q = rng.uniform(kin.q_min_rad, kin.q_max_rad, (8, 5))
        p0s, p1s = model.segments(q)
        cloud = _cloud(rng, p0s[0], p1s[0], r, int(rng.integers(1, 3000)))
        floor = None if trial % 3 else float(rng.uniform(-0.1, 0.1))
        cell = None if trial % 2 else float(rng.uniform(0.02, 0.3))
        world = CollisionWorld.build(cloud, floor_z_m=floor, horizon_m=0.1, cell_m=cell)
        for p0, p1 in zip(p0s, p1s, strict=True):
            _check_world(world, p0, p1, r, mask)
            negative += world.clearance(p0, p1, r, mask).clearance_m < 0
    assert negative > 30  # points inside capsules were exercised


@settings(max_examples=150, derandomize=True, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(0, 400),
    n_caps=st.integers(1, 6),
    cell_m=st.floats(0.01, 0.5),
    horizon_m=st.floats(0.001, 0.5),
    spread_m=st.sampled_from([0.05, 1.0, 30.0]),
)
def test_fast_clearance_equals_brute_on_arbitrary_segments(
    seed: int, n: int, n_caps: int, cell_m: float, horizon_m: float, spread_m: float
) -> None:
    rng = np.random.default_rng(seed)
    p0 = rng.uniform(-0.5, 0.5, (n_caps, 3))
    p1 = p0 + rng.normal(0, 0.2, (n_caps, 3)) * rng.integers(0, 2, (n_caps, 1))  # some points
    r = rng.uniform(0.005, 0.1, n_caps)
    mask = rng.uniform(size=n_caps) < 0.8
    cloud = rng.normal(0, spread_m, (n, 3))
    world = CollisionWorld.build(cloud, horizon_m=horizon_m, cell_m=cell_m)
    _check_world(world, p0, p1, r, mask)
    for margin in (-0.01, 0.0, 0.02, 0.3):
        fast = world.clear_batch(p0[None], p1[None], r, margin, mask)[0]
        assert fast == (world.clearance_brute(p0, p1, r, mask).clearance_m > margin)


def test_points_in_far_voxels_and_huge_clouds(model: CapsuleModel) -> None:
    rng = np.random.default_rng(12)
    r, mask = model.radius_m, model.world_mask
    p0, p1 = model.segments(np.zeros(5))
    # a few far points only (the nearest is metres away), and a cloud kilometres across that
    # forces coarser cells (the dense table is capped)
    far = rng.uniform(-40, 40, (50, 3)) + np.array([60.0, 0, 0])
    huge = np.concatenate([rng.uniform(-2000, 2000, (200, 3)), rng.uniform(-0.5, 0.5, (300, 3))])
    for cloud in (far, huge):
        world = CollisionWorld.build(cloud)
        _check_world(world, p0, p1, r, mask)
        assert world.clearance(p0, p1, r, mask).beyond_horizon or cloud is huge
    assert CollisionWorld.build(huge).grid.cell_m > 0.1


def test_horizon_boundary(model: CapsuleModel) -> None:
    """A point just inside the horizon counts exactly; just outside, the answer is the horizon."""
    a, b, r = np.array([[0.0, 0.0, 0.5]]), np.array([[0.2, 0.0, 0.5]]), np.array([0.04])
    horizon = 0.1
    for eps, inside in ((1e-7, True), (-1e-7, False)):
        point = np.array([[0.1, 0.0, 0.5 + r[0] + horizon - eps]])
        world = CollisionWorld.build(point, horizon_m=horizon)
        res = world.clearance(a, b, r)
        assert res.beyond_horizon is (not inside)
        if inside:
            assert res.clearance_m == pytest.approx(horizon - eps, abs=1e-12)
            np.testing.assert_array_equal(res.point_m, point[0])
        else:
            assert res.clearance_m == horizon and res.capsule_index == -1
        assert world.clearance(a, b, r, horizon_m=math.inf).clearance_m == pytest.approx(
            horizon - eps, abs=1e-12
        )


def test_negative_clearance_inside_a_capsule() -> None:
    a, b, r = np.array([[0.0, 0.0, 0.0]]), np.array([[1.0, 0.0, 0.0]]), np.array([0.05])
    world = CollisionWorld.build(np.array([[0.5, 0.01, 0.0], [0.5, 0.3, 0.0]]))
    res = world.clearance(a, b, r)
    assert res.clearance_m == pytest.approx(-0.04)
    assert res.obstacle == "point" and res.capsule_index == 0
    assert not world.clear_batch(a[None], b[None], r, 0.0)[0]


# ---- the floor and the empty world -----------------------------------------------------------
def test_empty_world_reports_no_obstacle(model: CapsuleModel) -> None:
    world = CollisionWorld.build(np.zeros((0, 3)))
    p0, p1 = model.segments(np.zeros(5))
    bounded = world.clearance(p0, p1, model.radius_m, model.world_mask)
    assert bounded.beyond_horizon and bounded.clearance_m == world.horizon_m
    assert bounded.capsule_index == -1 and bounded.point_m is None
    unbounded = world.clearance(p0, p1, model.radius_m, model.world_mask, horizon_m=math.inf)
    assert unbounded.clearance_m == math.inf and unbounded.capsule_index == -1
    assert world.n_points == 0
    batch = world.clear_batch(p0[None].repeat(3, 0), p1[None].repeat(3, 0), model.radius_m, 5.0)
    assert batch.all()


def test_floor_is_exact_and_reports_the_foot_point(kin: ArmKinematics, model: CapsuleModel) -> None:
    r, mask = model.radius_m, model.world_mask
    floor = 0.1
    world = CollisionWorld.build(np.zeros((0, 3)), floor_z_m=floor, horizon_m=0.5)
    p0, p1 = model.segments(np.zeros(5))
    res = world.clearance(p0, p1, r, mask)
    expected = np.where(mask, np.minimum(p0[:, 2], p1[:, 2]) - r - floor, np.inf)
    expected = np.where(mask & (expected >= 0.5), 0.5, expected)
    np.testing.assert_allclose(res.per_capsule_m, expected, atol=1e-15)
    c = res.capsule_index
    assert res.obstacle == "floor" and c == int(np.argmin(expected))
    low = p0[c] if p0[c, 2] <= p1[c, 2] else p1[c]
    np.testing.assert_allclose(res.point_m, [low[0], low[1], floor])
    # with points too, against the reference, over many configurations
    rng = np.random.default_rng(13)
    world = CollisionWorld.build(rng.uniform(-0.6, 0.6, (500, 3)), floor_z_m=0.05)
    q = rng.uniform(kin.q_min_rad, kin.q_max_rad, (200, 5))
    p0s, p1s = model.segments(q)
    floors = 0
    for p0, p1 in zip(p0s, p1s, strict=True):
        _check_world(world, p0, p1, r, mask)
        floors += world.clearance(p0, p1, r, mask).obstacle == "floor"
    assert floors > 10


def test_masked_capsules_take_no_part() -> None:
    a = np.array([[0.0, 0.0, 0.0], [5.0, 0.0, 0.0]])
    r = np.array([0.05, 0.05])
    world = CollisionWorld.build(np.array([[0.0, 0.0, 0.01]]))
    res = world.clearance(a, a, r, np.array([False, True]))
    assert res.per_capsule_m[0] == math.inf and res.capsule_index == -1
    assert world.clear_batch(a[None], a[None], r, 0.0, np.array([False, True]))[0]


def test_non_finite_segments_are_refused_or_not_clear() -> None:
    world = CollisionWorld.build(np.zeros((10, 3)))
    bad = np.array([[np.nan, 0.0, 0.0]])
    with pytest.raises(ValueError, match="finite"):
        world.clearance(bad, bad, np.array([0.05]))
    assert not world.clear_batch(bad[None], bad[None], np.array([0.05]), 0.0)[0]
    with pytest.raises(ValueError, match="finite"):
        CollisionWorld.build(np.array([[0.0, np.inf, 0.0]]))


# ---- the planner's batch ---------------------------------------------------------------------
def test_clear_batch_agrees_with_brute(kin: ArmKinematics, model: CapsuleModel) -> None:
    rng = np.random.default_rng(14)
    r, mask = model.radius_m, model.world_mask
    q = rng.uniform(kin.q_min_rad, kin.q_max_rad, (300, 5))
    p0s, p1s = model.segments(q)
    for trial in range(4):
        cloud = _cloud(rng, p0s[trial], p1s[trial], r, 2000)
        world = CollisionWorld.build(cloud, floor_z_m=None if trial % 2 else -0.02)
        ref = np.array(
            [
                world.clearance_brute(a, b, r, mask).clearance_m
                for a, b in zip(p0s, p1s, strict=True)
            ]
        )
        for margin in (-0.005, 0.0, 0.01, 0.05, 0.2):
            got = world.clear_batch(p0s, p1s, r, margin, mask)
            np.testing.assert_array_equal(got, ref > margin)


def test_module_level_brute_matches_world_brute(model: CapsuleModel) -> None:
    rng = np.random.default_rng(15)
    cloud = rng.uniform(-0.5, 0.5, (300, 3))
    p0, p1 = model.segments(np.zeros(5))
    world = CollisionWorld.build(cloud, floor_z_m=0.0)
    direct = clearance_brute(cloud, p0, p1, model.radius_m, mask=model.world_mask, floor_z_m=0.0)
    via_world = world.clearance_brute(p0, p1, model.radius_m, model.world_mask)
    assert direct.clearance_m == pytest.approx(via_world.clearance_m, abs=1e-15)


# ---- holding the world -----------------------------------------------------------------------
def test_holder_swaps_when_the_build_is_done_and_readers_never_wait(model: CapsuleModel) -> None:
    release = threading.Event()
    started = threading.Event()

    def gated_builder(points: F64, s: WorldSettings, map_id: str, version: int) -> CollisionWorld:
        started.set()
        assert release.wait(10)
        return CollisionWorld.build(points, floor_z_m=s.floor_z_m, map_id=map_id, version=version)

    holder = WorldHolder(builder=gated_builder)
    old = holder.current()
    assert old.n_points == 0 and old.version == 0
    p0, p1 = model.segments(np.zeros(5))
    future = holder.rebuild_async(np.array([[0.458, 0.0, 0.15]]), map_id="scan-1")
    assert started.wait(10)
    for _ in range(100):  # the build is held: readers keep the old world and get answers
        assert holder.current() is old
        assert holder.current().clearance(p0, p1, model.radius_m, model.world_mask).beyond_horizon
    assert not future.done()
    release.set()
    new = future.result(10)
    assert holder.current() is new and new.map_id == "scan-1" and new.version == 1
    assert holder.current().clearance(p0, p1, model.radius_m, model.world_mask).clearance_m < 0.1


def test_holder_keeps_the_newest_world_when_builds_finish_out_of_order() -> None:
    gates = {1: threading.Event(), 2: threading.Event()}

    def builder(points: F64, s: WorldSettings, map_id: str, version: int) -> CollisionWorld:
        assert gates[version].wait(10)
        return CollisionWorld.build(points, map_id=map_id, version=version)

    holder = WorldHolder(builder=builder)
    first = holder.rebuild_async(np.zeros((1, 3)), map_id="old")
    second = holder.rebuild_async(np.zeros((2, 3)), map_id="new")
    gates[2].set()
    assert second.result(10).version == 2
    gates[1].set()
    first.result(10)
    assert holder.current().map_id == "new"


def test_failed_build_leaves_the_current_world() -> None:
    holder = WorldHolder()
    before = holder.current()
    future = holder.rebuild_async(np.array([[np.nan, 0.0, 0.0]]))
    with pytest.raises(ValueError):
        future.result(10)
    assert holder.current() is before


def test_large_rebuild_in_background_while_current_keeps_answering(model: CapsuleModel) -> None:
    rng = np.random.default_rng(16)
    cloud = rng.uniform([-1.0, -1.0, 0.0], [1.0, 1.0, 1.0], (2_000_000, 3))
    holder = WorldHolder(WorldSettings(horizon_m=0.1))
    old = holder.current()
    p0, p1 = model.segments(np.zeros(5))
    future = holder.rebuild_async(cloud, map_id="big")
    latencies_s = []
    while not future.done():
        t0 = time.perf_counter()
        world = holder.current()
        res = world.clearance(p0, p1, model.radius_m, model.world_mask)
        if not future.done():
            latencies_s.append(time.perf_counter() - t0)
            assert world is old and res.beyond_horizon
    new = future.result(30)
    assert holder.current() is new and new.n_points == 2_000_000
    assert new.build_s > 0 and new.built_at > 0
    # many reads completed while the build ran, typically in microseconds: none waited for it
    # (loose bounds: the machine may be shared)
    assert len(latencies_s) > 10
    assert float(np.median(latencies_s)) < min(0.001, new.build_s / 10)


def test_read_only_inputs_do_not_compile_new_kernels(model: CapsuleModel) -> None:
    world = CollisionWorld.build(np.random.default_rng(17).uniform(-0.5, 0.5, (100, 3)))
    p0, p1 = model.segments(np.zeros(5))
    frozen = [x.copy() for x in (p0, p1, model.radius_m, model.world_mask)]
    for x in frozen:
        x.flags.writeable = False
    compiled = len(kernels._clearance.signatures), len(kernels._clear_batch.signatures)
    got = world.clearance(*frozen)
    ref = world.clearance_brute(p0, p1, model.radius_m, model.world_mask, horizon_m=0.1)
    assert_same(got, ref, p0, p1, model.radius_m)
    world.clear_batch(frozen[0][None], frozen[1][None], frozen[2], 0.0, frozen[3])
    assert (len(kernels._clearance.signatures), len(kernels._clear_batch.signatures)) == compiled
