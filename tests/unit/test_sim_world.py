"""The simulated world's ground truth: ray casts, surface distances, capsule clearance.

Default world (config/sim.toml): floor z = 0; wall box x 0.60..0.64, y -0.6..0.6, z 0..0.9;
pipe, a vertical cylinder at (0.35, 0.32), radius 0.05, z 0..0.9.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from rigconsole.config import Primitive, WorldConfig, load_config
from rigconsole.sim.world import SimWorld, capsule_clearance_brute_force

FLOOR, WALL, PIPE = 0, 1, 2


@pytest.fixture(scope="module")
def world() -> SimWorld:
    return SimWorld(load_config().sim.world)


@pytest.fixture(scope="module")
def odd_world() -> SimWorld:
    """Every primitive kind in general position: yawed box, tilted cylinder, tilted plane."""
    return SimWorld(
        WorldConfig(
            primitives=[
                Primitive(kind="plane", name="ramp", centre_m=(0, 0, 0.05), normal=(0.1, 0, 1)),
                Primitive(
                    kind="box",
                    name="crate",
                    centre_m=(0.3, 0.1, 0.2),
                    half_extents_m=(0.1, 0.05, 0.2),
                    yaw_rad=0.7,
                ),
                Primitive(
                    kind="cylinder",
                    name="duct",
                    centre_m=(0.1, 0.3, 0.5),
                    axis=(1, 1, 0.3),
                    radius_m=0.07,
                    half_length_m=0.2,
                ),
                Primitive(kind="sphere", name="tank", centre_m=(0.5, 0.5, 0.5), radius_m=0.1),
            ]
        )
    )


def test_raycast_hits_floor_wall_and_pipe_at_hand_computed_distances(world: SimWorld) -> None:
    origins = np.array(
        [
            [0.2, 0.0, 0.5],  # straight down to the floor
            [0.0, 0.0, 0.3],  # along +x to the wall's near face x = 0.60
            [0.35, 0.0, 0.3],  # along +y to the pipe's side y = 0.32 - 0.05
            [0.35, 0.32, 1.2],  # down onto the pipe's top cap z = 0.9
            [0.0, 0.0, 0.3],  # 45 deg down: floor at x = 0.3
            [0.0, 0.0, 0.5],  # straight up: nothing
            [0.62, 0.0, 0.3],  # inside the wall: out through its far face
        ]
    )
    dirs = np.array(
        [[0, 0, -1], [1, 0, 0], [0, 1, 0], [0, 0, -2], [1, 0, -1], [0, 0, 1], [1, 0, 0]],
        dtype=float,
    )
    dist, index = world.raycast(origins, dirs, 5.0, return_index=True)
    expected = [0.5, 0.60, 0.27, 0.3, 0.3 * math.sqrt(2), math.inf, 0.02]
    np.testing.assert_allclose(dist, expected, atol=1e-12)
    assert index.tolist() == [FLOOR, WALL, PIPE, PIPE, FLOOR, -1, WALL]


def test_raycast_reports_nothing_beyond_max_range(world: SimWorld) -> None:
    dist, index = world.raycast(
        np.array([[0.0, 0.0, 0.3]]), np.array([[1.0, 0, 0]]), 0.5, return_index=True
    )
    assert dist[0] == math.inf
    assert index[0] == -1


def test_raycast_handles_yawed_box_sphere_and_cylinder_caps() -> None:
    w = SimWorld(
        WorldConfig(
            primitives=[
                # turned 90 deg: its 0.2 m half width now lies along x
                Primitive(
                    kind="box",
                    name="b",
                    centre_m=(1, 0, 0),
                    half_extents_m=(0.1, 0.2, 0.3),
                    yaw_rad=math.pi / 2,
                ),
                Primitive(kind="sphere", name="s", centre_m=(0, 2, 0), radius_m=0.5),
                Primitive(
                    kind="cylinder",
                    name="c",
                    centre_m=(0, 0, 2),
                    axis=(1, 0, 0),
                    radius_m=0.1,
                    half_length_m=0.5,
                ),
            ]
        )
    )
    origins = np.array([[0, 0, 0], [0, 0, 0], [-2, 0, 2], [0, 0, 1], [0, 0, 1.0]], dtype=float)
    dirs = np.array([[1, 0, 0], [0, 1, 0], [1, 0, 0], [0, 0, 1], [1, 0, 0]], dtype=float)
    dist, index = w.raycast(origins, dirs, 10.0, return_index=True)
    np.testing.assert_allclose(dist, [0.8, 1.5, 1.5, 0.9, math.inf], atol=1e-12)
    assert index.tolist() == [0, 1, 2, 2, -1]


def test_raycast_hit_points_lie_on_a_surface(odd_world: SimWorld) -> None:
    rng = np.random.default_rng(3)
    origins = rng.uniform([-0.3, -0.3, 0.0], [0.9, 0.9, 1.2], (2000, 3))
    dirs = rng.normal(size=(2000, 3))
    dist = odd_world.raycast(origins, dirs, 5.0)
    hit = np.isfinite(dist)
    assert hit.sum() > 500
    unit = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    points = origins[hit] + dist[hit, None] * unit[hit]
    assert np.max(odd_world.distance_to_surface(points)) < 1e-9


def test_distance_to_surface_matches_hand_values(world: SimWorld) -> None:
    points = np.array(
        [
            [0.3, 0.0, 0.2],  # nearest: the floor, 0.2 below
            [0.35, 0.32, 1.0],  # 0.1 above the pipe's top
            [0.625, 0.0, 0.3],  # inside the wall, 0.015 from its far face
            [0.70, 0.0, 1.0],  # off the wall's top edge: hypot(0.06, 0.1)
        ]
    )
    expected = [0.2, 0.1, 0.015, math.hypot(0.06, 0.1)]
    np.testing.assert_allclose(world.distance_to_surface(points), expected, atol=1e-12)
    np.testing.assert_allclose(world.signed_distance(points)[2], -0.015, atol=1e-12)


def test_capsule_clearance_is_exact_on_hand_computed_capsules(world: SimWorld) -> None:
    p0 = np.array(
        [[0.0, -0.3, 0.3], [0.3, 0, 0.3], [0.5, 0, 0.3], [0.5, 0, 1.0], [0.35, 0.32, 1.0]]
    )
    p1 = np.array(
        [[0.0, 0.3, 0.3], [0.55, 0, 0.3], [0.7, 0, 0.3], [0.8, 0, 1.0], [0.35, 0.32, 1.0]]
    )
    radius = np.array([0.05, 0.02, 0.01, 0.03, 0.02])
    expected = [
        0.25,  # level over the floor
        0.03,  # its end 0.05 from the wall's face
        -0.03,  # through the wall: 0.02 deep at the middle, plus the radius
        0.07,  # over the wall's top
        0.08,  # a sphere over the pipe
    ]
    np.testing.assert_allclose(world.capsule_clearance(p0, p1, radius), expected, atol=1e-9)


def _random_capsules(rng: np.random.Generator, m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    p0 = rng.uniform([-0.2, -0.5, -0.1], [0.9, 0.8, 1.0], (m, 3))
    p1 = p0 + rng.normal(0.0, 0.15, (m, 3))
    p1[:10] = p0[:10]  # a few zero-length capsules (spheres)
    return p0, p1, rng.uniform(0.005, 0.1, m)


@pytest.mark.parametrize("which", ["world", "odd_world"])
def test_capsule_clearance_equals_brute_force_reference(
    which: str, request: pytest.FixtureRequest
) -> None:
    w: SimWorld = request.getfixturevalue(which)
    p0, p1, radius = _random_capsules(np.random.default_rng(11), 150)
    samples = 10001
    exact = w.capsule_clearance(p0, p1, radius)
    brute = capsule_clearance_brute_force(w, p0, p1, radius, samples=samples)
    assert (exact < 0).sum() > 10 and (exact > 0).sum() > 10  # both regimes are exercised
    # sampling never undercuts the true minimum and overshoots by at most half a sample step
    resolution = np.linalg.norm(p1 - p0, axis=1) / (2 * (samples - 1))
    assert np.all(exact <= brute + 1e-9)
    assert np.all(brute - exact <= resolution + 1e-9)


def test_capsule_clearance_per_primitive_takes_the_nearest(world: SimWorld) -> None:
    p0, p1, radius = _random_capsules(np.random.default_rng(5), 40)
    per = world.capsule_clearance_per_primitive(p0, p1, radius)
    assert per.shape == (40, 3)
    np.testing.assert_array_equal(world.capsule_clearance(p0, p1, radius), per.min(axis=1))


def test_sample_surface_points_lie_on_exposed_surfaces_inside_bounds(world: SimWorld) -> None:
    lo, hi, spacing = np.array([-0.1, -0.7, -0.05]), np.array([0.8, 0.7, 1.0]), 0.02
    points = world.sample_surface_points(spacing, lo, hi, np.random.default_rng(2))
    assert points.shape[1] == 3 and points.shape[0] > 1000
    assert np.all((points >= lo) & (points <= hi))
    assert np.max(world.distance_to_surface(points)) < 1e-9
    # none inside or touching another solid: the floor under the wall and the pipe is hidden
    per = world.signed_distance_per_primitive(points)
    assert np.all(np.sort(per, axis=1)[:, 1] > 1e-6)
    on_floor = np.abs(points[:, 2]) < 1e-9
    under_pipe = np.hypot(points[:, 0] - 0.35, points[:, 1] - 0.32) < 0.05
    assert on_floor.any() and not (on_floor & under_pipe).any()


def test_sample_surface_points_cover_what_a_ray_sees(world: SimWorld) -> None:
    lo, hi, spacing = np.array([-0.1, -0.7, -0.05]), np.array([0.8, 0.7, 1.0]), 0.02
    points = world.sample_surface_points(spacing, lo, hi, np.random.default_rng(2))
    rng = np.random.default_rng(4)
    dirs = rng.normal(size=(500, 3))
    origins = np.tile([0.2, 0.0, 0.4], (500, 1))
    dist = world.raycast(origins, dirs, 3.0)
    hits = origins + dist[:, None] * dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    hits = hits[np.isfinite(dist) & np.all((hits >= lo + 0.01) & (hits <= hi - 0.01), axis=1)]
    nearest, _ = cKDTree(points).query(hits)
    assert hits.shape[0] > 100
    assert np.max(nearest) <= spacing


def test_sample_surface_points_are_reproducible_with_a_seed(world: SimWorld) -> None:
    lo, hi = (-0.1, -0.7, -0.05), (0.8, 0.7, 1.0)
    a = world.sample_surface_points(0.05, lo, hi, np.random.default_rng(9))
    b = world.sample_surface_points(0.05, lo, hi, np.random.default_rng(9))
    np.testing.assert_array_equal(a, b)


def test_world_refuses_degenerate_primitives() -> None:
    bad = Primitive(kind="box", name="flat", half_extents_m=(0.1, 0.1, 0.0))
    with pytest.raises(ValueError, match="flat"):
        SimWorld(WorldConfig(primitives=[bad]))
