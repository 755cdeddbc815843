"""The static scene's compiled distances equal the simulator's analytic reference; the scene is
part of every collision world (and of the planner's edges) with or without a map."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rigconsole.collision import CollisionWorld, WorldHolder, WorldSettings
from rigconsole.collision.scene import StaticScene
from rigconsole.config import Primitive, WorldConfig
from rigconsole.sim.world import SimWorld, capsule_clearance_brute_force

TOL_M = 1e-8

PRIMS = [
    Primitive(kind="plane", name="slope", centre_m=(0.0, 0.0, -0.2), normal=(0.2, 0.1, 1.0)),
    Primitive(
        kind="box", name="wall", centre_m=(0.62, 0.0, 0.45), half_extents_m=(0.02, 0.6, 0.45)
    ),
    Primitive(
        kind="box",
        name="crate",
        centre_m=(0.3, -0.4, 0.1),
        half_extents_m=(0.1, 0.05, 0.1),
        yaw_rad=0.7,
    ),
    Primitive(
        kind="cylinder",
        name="pipe",
        centre_m=(0.35, 0.32, 0.45),
        axis=(0.1, 0.0, 1.0),
        radius_m=0.05,
        half_length_m=0.45,
    ),
    Primitive(kind="sphere", name="ball", centre_m=(-0.3, 0.3, 0.4), radius_m=0.08),
]


def _segments(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    p0 = rng.uniform((-0.6, -0.7, -0.1), (0.9, 0.7, 1.0), (n, 3))
    p1 = p0 + rng.normal(0.0, 0.15, (n, 3))
    return p0, p1, rng.uniform(0.01, 0.06, n)


def test_scene_clearance_equals_the_simulators_exact_geometry() -> None:
    rng = np.random.default_rng(5)
    scene = StaticScene.from_primitives(PRIMS)
    sim = SimWorld(WorldConfig(primitives=PRIMS))
    p0, p1, r = _segments(rng, 600)
    res = scene.clearance(p0, p1, r)
    truth = sim.capsule_clearance(p0, p1, r)
    np.testing.assert_allclose(res.per_capsule_m, truth, atol=TOL_M)
    assert res.clearance_m == pytest.approx(float(truth.min()), abs=TOL_M)
    assert res.obstacle == "scene"


def test_scene_clearance_agrees_with_the_brute_force_samples() -> None:
    rng = np.random.default_rng(6)
    scene = StaticScene.from_primitives(PRIMS)
    sim = SimWorld(WorldConfig(primitives=PRIMS))
    p0, p1, r = _segments(rng, 40)
    fast = scene.clearance(p0, p1, r).per_capsule_m
    brute = capsule_clearance_brute_force(sim, p0, p1, r, samples=4001)
    seg = np.linalg.norm(p1 - p0, axis=1)
    assert np.all(fast <= brute + 1e-9)  # never above the sampled truth
    assert np.all(brute - fast <= seg / (2 * 4000) + 1e-9)


def test_scene_clear_batch_agrees_with_its_clearance() -> None:
    rng = np.random.default_rng(7)
    scene = StaticScene.from_primitives(PRIMS)
    p0, p1, r = _segments(rng, 9 * 200)
    p0, p1, r9 = p0.reshape(200, 9, 3), p1.reshape(200, 9, 3), r[:9]
    for margin in (0.0, 0.03, 0.1):
        ok = scene.clear_batch(p0, p1, r9, margin)
        per = np.array([scene.clearance(a, b, r9).clearance_m for a, b in zip(p0, p1, strict=True)])
        assert np.array_equal(ok, per > margin)


def test_reported_point_lies_on_the_primitive_at_the_clearance() -> None:
    scene = StaticScene.from_primitives(PRIMS)
    sim = SimWorld(WorldConfig(primitives=PRIMS))
    p0, p1, r = np.array([[0.5, 0.0, 0.5]]), np.array([[0.5, 0.1, 0.6]]), np.array([0.03])
    res = scene.clearance(p0, p1, r)
    assert res.point_m is not None
    assert abs(float(sim.signed_distance(res.point_m[None])[0])) < 1e-7
    axis = np.linspace(p0[0], p1[0], 2001)
    gap = float(np.min(np.linalg.norm(axis - res.point_m, axis=1))) - r[0]
    assert gap == pytest.approx(res.clearance_m, abs=1e-4)


def test_known_geometry_is_in_the_world_without_a_map() -> None:
    scene = StaticScene.from_primitives(PRIMS[1:2])
    holder = WorldHolder(WorldSettings(floor_z_m=0.0, horizon_m=0.15, scene=scene))
    world = holder.current()
    assert world.n_points == 0
    p0, p1, r = np.array([[0.55, 0.0, 0.5]]), np.array([[0.55, 0.0, 0.6]]), np.array([0.03])
    res = world.clearance(p0, p1, r)
    assert res.obstacle == "scene"
    assert res.clearance_m == pytest.approx(0.62 - 0.02 - 0.55 - 0.03, abs=TOL_M)
    assert not world.clear_batch(p0[None], p1[None], r, 0.05)[0]
    assert world.clear_batch(p0[None], p1[None], r, 0.01)[0]
    # and it stays in every rebuilt world
    rebuilt = holder.rebuild(np.array([[2.0, 2.0, 2.0]]))
    assert rebuilt.clearance(p0, p1, r).obstacle == "scene"
    ref = rebuilt.clearance_brute(p0, p1, r)
    assert ref.clearance_m == pytest.approx(res.clearance_m, abs=TOL_M)


def test_scene_beyond_the_horizon_keeps_the_horizon_answer() -> None:
    scene = StaticScene.from_primitives(PRIMS[1:2])
    world = CollisionWorld.empty(horizon_m=0.1, scene=scene)
    p0, p1, r = np.array([[0.0, 0.0, 0.5]]), np.array([[0.0, 0.0, 0.6]]), np.array([0.03])
    res = world.clearance(p0, p1, r)
    assert res.clearance_m == pytest.approx(0.1)
    exact = world.clearance(p0, p1, r, horizon_m=math.inf)
    assert exact.clearance_m == pytest.approx(0.6 - 0.03, abs=TOL_M)


def test_planner_edges_see_the_scene_and_agree_with_the_reference() -> None:
    from rigconsole.collision import CapsuleModel
    from rigconsole.config import load_config
    from rigconsole.kinematics import ArmKinematics
    from rigconsole.planning.checker import Margins, StateChecker

    cfg = load_config()
    kin = ArmKinematics(cfg.arm)
    caps = CapsuleModel(cfg.arm, kin)
    scene = StaticScene.from_primitives(PRIMS[1:4])
    world = CollisionWorld.empty(floor_z_m=0.0, horizon_m=0.15, scene=scene)
    checker = StateChecker(cfg.arm, caps, world, Margins(0.042, 0.022), 0.005)
    rng = np.random.default_rng(8)
    qs = rng.uniform(kin.q_min_rad, kin.q_max_rad, (120, 5))
    blocked = 0
    for qa, qb in zip(qs[::2], qs[1::2], strict=True):
        fast = checker.edge_free(qa, qb)
        assert fast == checker.edge_free_reference(qa, qb)
        blocked += not fast
    assert blocked > 0  # the scene really blocks some edges
    empty = StateChecker(
        cfg.arm, caps, CollisionWorld.empty(floor_z_m=0.0), Margins(0.042, 0.022), 0.005
    )
    assert sum(empty.edge_free(a, b) for a, b in zip(qs[::2], qs[1::2], strict=True)) > 60 - blocked
