"""The guard judged by the simulator's true geometry (sim/world.py), not by its own map: with
no map, under override on a sampled map, and with known geometry from config."""

from __future__ import annotations

import numpy as np
import pytest

from rigconsole.collision.scene import StaticScene
from rigconsole.config import Primitive
from rigconsole.control.commands import Mode
from rigconsole.control.guard import GuardStatus
from rigconsole.sim.world import SimWorld
from support.guarded import CFG, Guarded, make_guarded

HOME = np.array(CFG.arm.named_poses["home"])
SCAN = np.array(CFG.arm.named_poses["scan"])
TRUTH = SimWorld(CFG.sim.world)  # floor, wall, pipe: what the arm can really hit
NO_MAP = CFG.guard.no_map_speed_fraction


def true_clearance_m(g: Guarded) -> float:
    p0, p1 = g.capsules.segments(g.arm.read_joints())
    m = g.capsules.world_mask
    return float(np.min(TRUTH.capsule_clearance(p0[m], p1[m], g.capsules.radius_m[m])))


def drive(g: Guarded, mode: Mode, v: tuple[float, ...], ticks: int) -> tuple[float, set[str]]:
    """Hold a command; the smallest true clearance on the way and every status seen."""
    worst, seen = np.inf, set()
    for _ in range(ticks):
        g.jog(mode, v, 1)
        worst = min(worst, true_clearance_m(g))
        seen.add(g.guard.report().status.value)  # type: ignore[union-attr]
    return worst, seen


def test_without_a_map_a_jog_towards_the_pipe_never_moves_and_never_says_clear() -> None:
    # the first bug: at start-up this jog drove the base through the pipe (-84 mm,
    # 316 contact ticks) while the guard said "clear"
    g = make_guarded(None, q0=HOME)
    worst, seen = drive(g, Mode.JOINT, (1, 0, 0, 0, 0), 400)
    assert "clear" not in seen and seen <= {"no_map"}
    assert worst > 0.0
    assert float(np.max(np.abs(g.arm.read_joints() - HOME))) < 1e-9  # nothing moved
    report = g.guard.report()
    assert report is not None and report.no_map and report.status is GuardStatus.NO_MAP


def test_unmapped_motion_needs_the_held_acknowledgement_capped_logged_and_lapsing() -> None:
    g = make_guarded(None)
    g.guard.set_unmapped(True, by="operator")
    g.jog(Mode.JOINT, (1, 0, 0, 0, 0), 80)
    frac = abs(g.loop.snapshot().setpoint_qd_rad_s[0]) / g.loop.params.v_max_rad_s[0]
    assert frac == pytest.approx(NO_MAP, rel=1e-6)
    report = g.guard.report()
    assert report is not None and report.unmapped and report.unmapped_by == "operator"
    assert report.status is GuardStatus.NO_MAP  # acknowledged, still never "clear"
    assert [k for k, _, _ in g.events].count("unmapped_on") == 1
    g.clock.advance(CFG.guard.unmapped_timeout_s + 1)
    g.jog(Mode.JOINT, (1, 0, 0, 0, 0), 60)
    assert any(k == "unmapped_expired" for k, _, _ in g.events)
    assert float(np.max(np.abs(g.loop.snapshot().setpoint_qd_rad_s))) == 0.0  # braked, held
    g.guard.set_unmapped(True, by="operator")
    g.guard.set_unmapped(False, by="operator")
    assert [k for k, _, _ in g.events][-1] == "unmapped_off"


def test_without_a_map_the_start_up_line_to_the_scan_pose_is_followed_and_nothing_else() -> None:
    g = make_guarded(None, q0=HOME)
    g.guard.set_unmapped_line(HOME, SCAN)
    d = (SCAN - HOME) / g.loop.params.v_max_rad_s
    along = tuple(float(x) for x in d / np.max(np.abs(d)))
    worst, seen = drive(g, Mode.JOINT, along, 100)
    q = g.arm.read_joints()
    moved = q - HOME
    assert float(np.linalg.norm(moved)) > 0.05 and "clear" not in seen and worst > 0
    cos = float(moved @ (SCAN - HOME)) / (np.linalg.norm(moved) * np.linalg.norm(SCAN - HOME))
    assert cos > 0.999  # along the line
    before = g.arm.read_joints().copy()
    g.tick(100)  # come to rest
    before = g.arm.read_joints().copy()
    drive(g, Mode.JOINT, (0, 0, 0, 0, 1), 60)  # off the line: refused
    assert float(np.max(np.abs(g.arm.read_joints() - before))) < 0.01


def test_without_a_map_a_retreat_from_the_known_geometry_is_allowed_and_an_approach_is_not() -> (
    None
):
    g = make_guarded(None, q0=SCAN)
    tcp = g.kin.tcp_m(SCAN)
    box = Primitive(
        kind="box", name="bracket", centre_m=(tcp[0] + 0.12, tcp[1], tcp[2]),
        half_extents_m=(0.05, 0.1, 0.1),
    )  # fmt: skip
    g = make_guarded(None, q0=SCAN, scene=StaticScene.from_primitives([box]))
    g.tick(2)
    start = g.guard.report()
    assert start is not None and start.obstacle == "scene"
    q0 = g.arm.read_joints().copy()
    drive(g, Mode.XYZ, (1, 0, 0, 0, 0), 80)  # towards the bracket: held
    assert float(np.max(np.abs(g.arm.read_joints() - q0))) < 1e-3
    drive(g, Mode.XYZ, (-1, 0, 0, 0, 0), 80)  # away from it: allowed
    assert float(np.max(np.abs(g.arm.read_joints() - q0))) > 0.02


def test_known_geometry_from_config_stops_the_arm_with_or_without_a_map() -> None:
    tcp = CFG.arm.named_poses["scan"]
    for points in (None, np.array([[3.0, 3.0, 3.0]])):
        g = make_guarded(points, q0=np.array(tcp))
        x = g.kin.tcp_m(g.arm.read_joints())
        box = Primitive(
            kind="box", name="frame", centre_m=(x[0] + 0.12, x[1], x[2]),
            half_extents_m=(0.02, 0.3, 0.3),
        )  # fmt: skip
        scene = StaticScene.from_primitives([box])
        g = make_guarded(points, q0=np.array(tcp), scene=scene)
        g.guard.set_unmapped(True, by="operator")
        worst = np.inf
        for _ in range(600):
            g.jog(Mode.XYZ, (1, 0, 0, 0, 0), 1)
            p0, p1 = g.capsules.segments(g.arm.read_joints())
            m = g.capsules.world_mask
            worst = min(
                worst, float(scene.clearance(p0[m], p1[m], g.capsules.radius_m[m]).clearance_m)
            )
        report = g.guard.report()
        assert report is not None and report.obstacle == "scene"
        assert report.status is not GuardStatus.CLEAR
        assert CFG.guard.base_margin_m <= worst < CFG.guard.base_margin_m + 0.02


def _sampled_map(spacing_m: float) -> np.ndarray:
    rng = np.random.default_rng(4)
    pts = TRUTH.sample_surface_points(spacing_m, (-0.8, -0.8, 0.0), (0.9, 0.8, 1.0), rng)
    return pts[pts[:, 2] > 0.005]


def _override_at_the_wall(inflation: np.ndarray | None, spacing_m: float) -> float:
    """Override held, the tool driven at the wall (fingers first) for 15 s."""
    q0 = np.array([0.0, -0.448, 0.151, -0.489, 0.0])  # the tool 6 cm from the wall
    g = make_guarded(_sampled_map(spacing_m), q0=q0, inflation_m=inflation)
    worst = np.inf
    for k in range(1500):
        if k % 40 == 0:
            g.guard.set_override(True, by="operator")  # held
        g.jog(Mode.XYZ, (1, 0, -0.5, 1, 0), 1)
        worst = min(worst, true_clearance_m(g))
    assert g.guard.report().override  # type: ignore[union-attr]
    return worst


@pytest.mark.timeout(600)
def test_override_on_a_sampled_map_never_touches_the_true_surface() -> None:
    # the second bug: under override the guard believed 2.6 mm to the nearest map
    # point while the arm sat 0.6 mm inside the pipe; between points the surface is closer
    assert _override_at_the_wall(None, 0.05) >= 0.0
    # without the uncertainty term (the old guard) the same drive goes into the wall
    n = len(_sampled_map(0.05))
    assert _override_at_the_wall(np.zeros(n), 0.05) < 0.0


def test_the_truth_benchmark_guards_the_floor_after_every_map_swap() -> None:
    """The episodes judge the product's guard: a map swapped in (no map, thinned maps) keeps
    the floor, as the product's WorldHolder does (a holder without settings dropped it)."""
    from rigconsole.bench.guard_episodes import make_env
    from rigconsole.bench.guard_truth import use_map

    env = make_env(seed=1)
    for points in (np.zeros((0, 3)), env.map_points_m[::10]):
        use_map(env, points)
        assert env.guard.world.current().floor_z_m == CFG.guard.floor_z_m
    g = make_guarded(None)
    g.holder.rebuild(np.zeros((0, 3)))
    assert g.holder.current().floor_z_m == CFG.guard.floor_z_m
