"""Ray carving: the compiled kernels equal their brute-force references, a beam frees only what
lies inside it (rays passing beside a surface leave it alone), and the grid's free / occupied /
unknown states follow the rays."""

from __future__ import annotations

import math

import numpy as np

from rigconsole.config import load_config
from rigconsole.mapping.occupancy import FREE, OCCUPIED, UNKNOWN, GridSpec, OccupancyGrid
from rigconsole.mapping.ray_kernels import (
    carve_counts,
    carve_counts_reference,
    point_evidence,
    point_evidence_reference,
)
from rigconsole.mapping.rays import Rays

CFG = load_config()
LO = np.array([-0.3, -0.3, 0.0])
DIMS = np.array([30, 30, 25], np.int64)
VOXEL = 0.02
TAN = math.tan(0.02)


def _random_rays(rng: np.random.Generator, n: int) -> Rays:
    origin = rng.uniform((-0.1, -0.1, 0.1), (0.1, 0.1, 0.3), (n, 3))
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1)[:, None]
    rng_m = rng.uniform(0.05, 0.8, n)
    hit = rng.random(n) < 0.7
    carves = rng.random(n) < 0.9
    return Rays(origin, direction, rng_m, rng.uniform(0.005, 0.03, n), hit, carves)


def test_carve_counts_equal_the_brute_force_reference() -> None:
    rng = np.random.default_rng(3)
    for n in (1, 40, 300):
        r = _random_rays(rng, n)
        args = (r.origin_m, r.direction, r.range_m, r.slack_m, r.carves, r.hit, LO, VOXEL, DIMS)
        for tan in (TAN, math.tan(0.08)):
            free, hit = carve_counts(*args, tan, 0.1)
            free_ref, hit_ref = carve_counts_reference(*args, tan, 0.1)
            assert np.array_equal(free, free_ref)
            assert np.array_equal(hit, hit_ref)
            if n == 300:
                assert free.sum() > 100 and hit.sum() > 50  # the comparison is not vacuous


def test_point_evidence_equals_the_brute_force_reference() -> None:
    rng = np.random.default_rng(4)
    for n_rays, n_pts in ((1, 10), (50, 2000), (400, 5000)):
        r = _random_rays(rng, n_rays)
        # points on the rays' ends and along them, and some anywhere
        k = rng.integers(0, n_rays, n_pts)
        along = rng.uniform(0.05, 1.1, n_pts) * r.range_m[k]
        pts = r.origin_m[k] + along[:, None] * r.direction[k] + rng.normal(0, 0.004, (n_pts, 3))
        pts[: n_pts // 5] = rng.uniform(LO, LO + DIMS * VOXEL * 1.1, (n_pts // 5, 3))
        eligible = rng.random(n_pts) < 0.9
        args = (r.origin_m, r.direction, r.range_m, r.slack_m, r.carves, r.hit, pts, eligible)
        c, s = point_evidence(*args, LO, VOXEL, DIMS, TAN, 0.1)
        c_ref, s_ref = point_evidence_reference(*args, LO, VOXEL, DIMS, TAN, 0.1)
        assert np.array_equal(c, c_ref)
        assert np.array_equal(s, s_ref)
        if n_rays == 400:
            assert c.sum() > 100 and s.sum() > 20


def _surface(x_m: float) -> np.ndarray:
    """A true surface: points 2 mm apart on the plane x = x_m, y in [0, 0.1], z in 0.1..0.3."""
    ys, zs = np.meshgrid(np.arange(0.0, 0.1, 0.002), np.arange(0.1, 0.3, 0.002))
    return np.column_stack([np.full(ys.size, x_m), ys.ravel(), zs.ravel()])


def _rays_beside(surface_y_m: float, gap_m: float, x_far_m: float) -> Rays:
    """Rays parallel to the surface (along +x), their beams' edges ``gap_m`` beside it (y < 0
    side), each reading the far wall at ``x_far_m``: they pass the surface and see past it."""
    zs = np.arange(0.11, 0.29, 0.003)
    n = len(zs)
    origin = np.column_stack([np.zeros(n), np.zeros(n), zs])
    radius_at_far = x_far_m * TAN
    origin[:, 1] = surface_y_m - gap_m - radius_at_far
    direction = np.tile([1.0, 0.0, 0.0], (n, 1))
    return Rays(origin, direction, np.full(n, x_far_m), np.full(n, 0.01),
                np.ones(n, bool), np.ones(n, bool))  # fmt: skip


def test_rays_passing_beside_a_true_surface_do_not_carve_it() -> None:
    """A surface at x = 0.3 m; rays along +x read a wall at 0.7 m, their beams passing 1 mm
    beside the surface's edge (y = 0): no point of it is contradicted. The same rays shifted
    onto it contradict it, so the test can fail."""
    pts = _surface(0.3)
    eligible = np.ones(len(pts), bool)
    beside = _rays_beside(0.0, 0.001, 0.7)
    dims = np.array([60, 30, 25], np.int64)  # x to 0.9 m
    args = (pts, eligible, LO, VOXEL, dims, TAN, 0.1)
    c, _ = point_evidence(beside.origin_m, beside.direction, beside.range_m, beside.slack_m,
                          beside.carves, beside.hit, *args)  # fmt: skip
    assert int(c.sum()) == 0
    onto = Rays(beside.origin_m + np.array([0.0, 0.03, 0.0]), beside.direction, beside.range_m,
                beside.slack_m, beside.hit, beside.carves)  # fmt: skip
    c2, _ = point_evidence(onto.origin_m, onto.direction, onto.range_m, onto.slack_m,
                           onto.carves, onto.hit, *args)  # fmt: skip
    assert int(np.count_nonzero(c2)) > 50
    # a thin-ray model (zero beam width) would not see them at all: the beam is what carves
    thin = (pts, eligible, LO, VOXEL, dims, 0.0, 0.1)
    c3, _ = point_evidence(onto.origin_m, onto.direction, onto.range_m, onto.slack_m,
                           onto.carves, onto.hit, *thin)  # fmt: skip
    assert int(np.count_nonzero(c3)) < int(np.count_nonzero(c2))


def test_a_reading_frees_its_beam_up_to_the_reading_and_marks_its_end_occupied() -> None:
    cfg = CFG.mapping.model_copy(update={"lo_m": (-0.3, -0.3, 0.0), "hi_m": (0.9, 0.3, 0.5)})
    spec = GridSpec.from_config(cfg)
    grid = OccupancyGrid(spec, cfg, 0.02)
    assert grid.counts()["unknown"] == spec.n_voxels
    o = np.array([[0.0, 0.01, 0.21]])
    u = np.array([[1.0, 0.0, 0.0]])
    for _ in range(3):  # three scans confirm the echo at 0.6 m
        grid.apply_scan(Rays(o, u, np.array([0.6]), np.array([0.01]), np.ones(1, bool),
                             np.ones(1, bool)))  # fmt: skip
    st = grid.states()
    along = spec.centres_m(np.arange(spec.n_voxels))
    on_axis = (np.abs(along[:, 1] - 0.01) < 0.011) & (np.abs(along[:, 2] - 0.21) < 0.011)
    idx, _ = spec.flat_index(np.array([[0.3, 0.01, 0.21], [0.6, 0.01, 0.21], [0.8, 0.01, 0.21]]))
    assert st[idx[0]] == FREE
    assert st[idx[1]] == OCCUPIED
    assert st[idx[2]] == UNKNOWN  # beyond the echo nothing is known
    near, _ = spec.flat_index(np.array([[0.05, 0.01, 0.21]]))
    assert st[near[0]] == UNKNOWN  # nearer than carve_min_range_m nothing is observed
    assert np.all(st[~on_axis] == UNKNOWN)  # nothing outside the beam
    # a no-echo reading (max range, not a hit) frees without an occupied end
    grid.apply_scan(Rays(o + np.array([0.0, 0.0, 0.1]), u, np.array([0.8]), np.array([0.01]),
                         np.zeros(1, bool), np.ones(1, bool)))  # fmt: skip
    assert grid.counts()["occupied"] == 1
