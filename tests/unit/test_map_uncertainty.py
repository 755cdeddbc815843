"""The map's uncertainty: per-point inflation in the voxel grid equals the brute-force reference;
the local sampling gap equals its reference and grows where the map is sparse."""

from __future__ import annotations

import numpy as np
import pytest

from rigconsole.collision import CapsuleModel, CollisionWorld, WorldHolder
from rigconsole.collision.gaps import sampling_gap_brute, sampling_gap_m
from rigconsole.config import load_config
from rigconsole.kinematics import ArmKinematics

TOL_M = 1e-9
CFG = load_config()


@pytest.fixture(scope="module")
def model() -> CapsuleModel:
    return CapsuleModel(CFG.arm, ArmKinematics(CFG.arm))


def _lattice_wall(step_m: float, rows_every: int = 1) -> np.ndarray:
    ys = np.arange(-0.3, 0.3 + 1e-9, step_m)
    zs = np.arange(0.2, 0.8 + 1e-9, step_m)[::rows_every]
    yy, zz = np.meshgrid(ys, zs)
    return np.column_stack([np.full(yy.size, 0.45), yy.ravel(), zz.ravel()])


@pytest.mark.timeout(600)
def test_inflated_points_equal_the_brute_force_reference(model: CapsuleModel) -> None:
    rng = np.random.default_rng(1)
    kin = ArmKinematics(CFG.arm)
    for n in (50, 2_000, 8_000):
        pts = rng.uniform((-0.6, -0.6, 0.0), (0.7, 0.6, 0.9), (n, 3))
        infl = rng.uniform(0.0, 0.08, n) * (rng.random(n) < 0.7)
        world = CollisionWorld.build(pts, floor_z_m=0.0, horizon_m=0.15, inflation_m=infl)
        assert world.grid.max_inflation_m == pytest.approx(float(infl.max()))
        qs = rng.uniform(kin.q_min_rad, kin.q_max_rad, (30, 5))
        p0s, p1s = model.segments(qs)
        for p0, p1 in zip(p0s, p1s, strict=True):
            for horizon in (0.15, np.inf):
                fast = world.clearance(p0, p1, model.radius_m, model.world_mask, horizon_m=horizon)
                ref = world.clearance_brute(
                    p0, p1, model.radius_m, model.world_mask, horizon_m=horizon
                )
                assert fast.clearance_m == pytest.approx(ref.clearance_m, abs=TOL_M)
                assert fast.beyond_horizon == ref.beyond_horizon
        for margin in (0.0, 0.03, 0.1):
            ok = world.clear_batch(p0s, p1s, model.radius_m, margin, model.world_mask)
            ref_c = np.array(
                [
                    world.clearance_brute(a, b, model.radius_m, model.world_mask).clearance_m
                    for a, b in zip(p0s, p1s, strict=True)
                ]
            )
            assert np.array_equal(ok, ref_c > margin)


def test_inflation_subtracts_from_the_clearance_of_its_point() -> None:
    pts = np.array([[0.5, 0.0, 0.5]])
    p0, p1, r = np.array([[0.3, 0.0, 0.5]]), np.array([[0.3, 0.0, 0.6]]), np.array([0.05])
    plain = CollisionWorld.build(pts, horizon_m=0.3)
    inflated = CollisionWorld.build(pts, horizon_m=0.3, inflation_m=np.array([0.04]))
    assert plain.clearance(p0, p1, r).clearance_m == pytest.approx(0.15)
    assert inflated.clearance(p0, p1, r).clearance_m == pytest.approx(0.11)


def test_holder_rebuilds_with_inflation() -> None:
    holder = WorldHolder()
    world = holder.rebuild(np.array([[0.5, 0.0, 0.5]]), inflation_m=np.array([0.02]))
    assert world.inflation_m[0] == pytest.approx(0.02)
    fut = holder.rebuild_async(np.array([[0.5, 0.0, 0.5]]), inflation_m=np.array([0.03]))
    assert fut.result(10).inflation_m[0] == pytest.approx(0.03)


def test_sampling_gap_equals_the_brute_force_reference() -> None:
    rng = np.random.default_rng(2)
    wall = _lattice_wall(0.01)
    for pts in (
        rng.uniform(-0.3, 0.3, (800, 3)),
        wall[rng.random(len(wall)) < 0.25],
        _lattice_wall(0.01, rows_every=10),
        wall + rng.normal(0, 0.002, wall.shape),
    ):
        # off the exact lattice: a direction exactly on a sector boundary may round either way
        pts = pts[:1500] + rng.normal(0.0, 1e-5, pts[:1500].shape)
        np.testing.assert_allclose(sampling_gap_m(pts, 0.2), sampling_gap_brute(pts, 0.2))


def test_sampling_gap_grows_where_the_map_is_sparse() -> None:
    rng = np.random.default_rng(3)
    dense = _lattice_wall(0.01)
    inner = (np.abs(dense[:, 1]) < 0.2) & (np.abs(dense[:, 2] - 0.5) < 0.2)
    # a square raster: the diagonal neighbour's distance (>= twice the covering radius h / sqrt 2)
    assert np.median(sampling_gap_m(dense, 0.2)[inner]) == pytest.approx(0.01 * 2**0.5, abs=1e-6)
    rows = _lattice_wall(0.01, rows_every=10)  # every 10th row: rows 10 cm apart
    inner_r = (np.abs(rows[:, 1]) < 0.2) & (np.abs(rows[:, 2] - 0.5) < 0.2)
    assert np.min(sampling_gap_m(rows, 0.2)[inner_r]) >= 0.1 - 1e-9
    thin = dense[rng.random(len(dense)) < 0.1]
    inner_t = (np.abs(thin[:, 1]) < 0.2) & (np.abs(thin[:, 2] - 0.5) < 0.2)
    assert np.median(sampling_gap_m(thin, 0.2)[inner_t]) > 0.03
    assert sampling_gap_m(np.array([[0.0, 0.0, 0.0]]), 0.2)[0] == pytest.approx(0.2)
