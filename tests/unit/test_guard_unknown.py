"""Unknown space and the guard: the distance-to-unknown field never over-estimates (against a
brute-force reference), the guard caps the speed near unknown space by policy (graded, never
above the cap), "hold" holds the arm at it unless acknowledged, and a live map made from
simulated scans keeps every true-geometry episode free of contact."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rigconsole.bench.map_scans import Scanner, main_pattern
from rigconsole.collision import UnknownSpace
from rigconsole.collision.unknown import UnknownField
from rigconsole.control.commands import Mode
from rigconsole.mapping.livemap import LiveMap
from rigconsole.sim.world import SimWorld
from support.guarded import CFG, Guarded, make_guarded

VOXEL = 0.02
LO = (-0.8, -0.8, 0.0)
DIMS = (85, 80, 50)
F = CFG.guard.no_map_speed_fraction
TRUTH = SimWorld(CFG.sim.world)


def _brute_distance(
    points: np.ndarray, mask: np.ndarray, lo: np.ndarray, voxel: float
) -> np.ndarray:
    """Exact distance from points to the union of the unknown voxels' cubes and the outside
    of the grid."""
    idx = np.argwhere(mask)
    cmin = lo + idx * voxel
    cmax = cmin + voxel
    hi = lo + np.array(mask.shape) * voxel
    out = []
    for p in points:
        gap = np.maximum(np.maximum(cmin - p, p - cmax), 0.0)
        d = float(np.min(np.linalg.norm(gap, axis=1))) if len(idx) else math.inf
        outside = float(np.min(np.concatenate([p - lo, hi - p])))
        out.append(min(d, max(outside, 0.0)))
    return np.array(out)


def test_the_unknown_field_never_over_estimates_the_distance() -> None:
    rng = np.random.default_rng(5)
    lo = np.array([0.0, 0.0, 0.0])
    for density in (0.002, 0.02, 0.2):
        mask = rng.random((20, 18, 15)) < density
        field = UnknownField.from_mask(mask, (0.0, 0.0, 0.0), VOXEL)
        pts = rng.uniform(lo, lo + np.array(mask.shape) * VOXEL, (300, 3))
        got = field.point_distance_m(pts)
        ref = _brute_distance(pts, mask, lo, VOXEL)
        assert np.all(got <= ref + 1e-9)  # cautious: never farther than the truth
        assert np.all(got >= ref - 2 * math.sqrt(3) * VOXEL - 1e-9)  # and not much nearer
        if density < 0.01:
            assert np.count_nonzero(got > 0) > 10  # the bound is not vacuous


def _guarded_with_unknown(mask: np.ndarray, policy: str = "slow") -> Guarded:
    gcfg = CFG.guard.model_copy(update={"unknown_policy": policy})
    far = np.array([[2.0, 2.0, 0.5]])  # a map point far away: there is a map
    g = make_guarded(far, guard_cfg=gcfg)
    g.holder.rebuild(far, inflation_m=np.zeros(1), unknown=UnknownSpace.of(mask, LO, VOXEL))
    g.guard.reset()
    return g


def _speed_ratio(g: Guarded) -> float:
    qd = g.loop.snapshot().setpoint_qd_rad_s
    return float(np.max(np.abs(qd) / g.loop.params.v_max_rad_s))


def test_inside_unknown_space_the_arm_moves_at_most_at_the_no_map_speed() -> None:
    g = _guarded_with_unknown(np.ones(DIMS, bool))
    worst = 0.0
    for _ in range(150):
        g.jog(Mode.JOINT, (1, 0, 0, 0, 0), 1)
        worst = max(worst, _speed_ratio(g))
    report = g.guard.report()
    assert report is not None and report.unknown_distance_m is not None
    assert report.unknown_distance_m <= 0.0 and report.unknown_speed_cap == pytest.approx(F)
    assert worst <= F + 1e-9 and worst > 0.9 * F  # it moves, capped


def test_far_from_unknown_space_full_speed_and_the_cap_is_graded_in_between() -> None:
    g = _guarded_with_unknown(np.zeros(DIMS, bool))  # everything observed (the grid's edge
    # is still unknown: the arm at the scan pose is well inside it)
    g.jog(Mode.JOINT, (0, 0, 0, 0, 1), 60)
    report = g.guard.report()
    assert report is not None and report.unknown_distance_m is not None
    d = report.unknown_distance_m
    cap = g.guard.unknown_cap(d)
    assert report.unknown_speed_cap == pytest.approx(cap)
    assert _speed_ratio(g) <= cap + 1e-9
    assert g.guard.unknown_cap(CFG.guard.unknown_caution_m) == 1.0
    assert g.guard.unknown_cap(0.5 * CFG.guard.unknown_caution_m) == pytest.approx((1 + F) / 2)
    assert g.guard.unknown_cap(-0.1) == pytest.approx(F)


def test_hold_policy_holds_at_unknown_space_until_acknowledged() -> None:
    g = _guarded_with_unknown(np.ones(DIMS, bool), policy="hold")
    q0 = g.arm.read_joints().copy()
    g.jog(Mode.JOINT, (1, 0, 0, 0, 0), 100)
    assert float(np.max(np.abs(g.arm.read_joints() - q0))) < 1e-6  # held
    report = g.guard.report()
    assert report is not None and "unknown" in report.reason
    g.guard.set_unmapped(True, by="operator")
    g.jog(Mode.JOINT, (1, 0, 0, 0, 0), 100)
    assert float(np.max(np.abs(g.arm.read_joints() - q0))) > 0.01  # acknowledged: moves
    assert _speed_ratio(g) <= F + 1e-9


def _live_map_world(g: Guarded) -> None:
    """The guard's world becomes the live map of one simulated main scan from the scan pose."""
    q = np.array(CFG.arm.named_poses["scan"])
    scanner = Scanner(CFG, TRUTH, q, np.random.default_rng(9))
    scan = scanner.scan_input(1, scanner.readings(*main_pattern(CFG.scan.main)))
    live = LiveMap(CFG.mapping, CFG.guard.beam_half_angle_rad)
    live.add_scan(scan)
    pts, terms = live.kept_points()
    from rigconsole.collision.gaps import sampling_gap_m

    infl = sampling_gap_m(pts, CFG.guard.map_max_gap_m) + terms
    spec = live.grid.spec
    unknown = UnknownSpace.of(live.grid.unknown_mask(), spec.lo_m, spec.voxel_m)
    g.holder.rebuild(pts, inflation_m=infl, unknown=unknown)
    g.guard.reset()


@pytest.mark.timeout(900)
def test_true_geometry_episodes_on_a_live_map_make_no_contact() -> None:
    """Random jogs from the scan pose, at every speed, with the guard on a live map (its
    unknown space capping the speed): the simulator's exact world is never touched."""
    g = make_guarded(np.array([[2.0, 2.0, 0.5]]))
    _live_map_world(g)
    rng = np.random.default_rng(21)
    m = g.capsules.world_mask
    contacts, capped_ticks, ticks = 0, 0, 0
    q_scan = np.array(CFG.arm.named_poses["scan"])
    for _episode in range(40):
        g.arm.place(q_scan + rng.uniform(-0.3, 0.3, 5) * [1, 0.5, 0.5, 1, 1])
        g.loop.request_resync()
        g.guard.reset()
        g.loop.set_speed_level(int(rng.integers(0, 5)))
        for _ in range(4):
            mode = Mode.XYZ if rng.random() < 0.5 else Mode.JOINT
            v = tuple(float(x) for x in rng.uniform(-1, 1, 5))
            for _ in range(int(rng.integers(10, 40))):
                g.jog(mode, v, 1)
                p0, p1 = g.capsules.segments(g.arm.read_joints())
                true_c = float(
                    np.min(TRUTH.capsule_clearance(p0[m], p1[m], g.capsules.radius_m[m]))
                )
                contacts += int(true_c < 0)
                report = g.guard.report()
                capped_ticks += int(report is not None and report.unknown_speed_cap < 1.0)
                ticks += 1
    assert contacts == 0
    assert capped_ticks > 0.05 * ticks  # unknown space was near and mattered
