"""The 3D view's unknown-space shell: the arm's neighbourhood computed from its bounding box
agrees exactly with the whole-grid reference, and a moving arm refreshes it at a bounded rate
(it is a display: recomputing it at the viz rate cost ~50 MB of temporaries each time)."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
import viser

from rigconsole.collision import CapsuleModel
from rigconsole.config import load_config
from rigconsole.kinematics.arm import ArmKinematics
from rigconsole.mapping.livemap import LiveMap
from rigconsole.viz.livemap_layer import (
    NEAR_M,
    REFRESH_MIN_S,
    LiveMapLayer,
    unknown_near,
    unknown_near_reference,
)

CFG = load_config()
KIN = ArmKinematics(CFG.arm)
CAPS = CapsuleModel(CFG.arm, KIN)


def _segments(q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    p0, p1 = CAPS.segments(q)
    m = CAPS.world_mask
    return p0[m], p1[m], CAPS.radius_m[m]


def _live(rng: np.random.Generator, seen_fraction: float) -> LiveMap:
    live = LiveMap(CFG.mapping, CFG.guard.beam_half_angle_rad)
    live.grid.seen[:] = rng.random(live.grid.spec.n_voxels) < seen_fraction
    return live


def _random_q(rng: np.random.Generator) -> np.ndarray:
    lo = np.array([j.min_rad for j in CFG.arm.joints])
    hi = np.array([j.max_rad for j in CFG.arm.joints])
    return rng.uniform(lo, hi)


@pytest.mark.parametrize("seed", range(6))
def test_the_boxed_unknown_shell_equals_the_whole_grid_reference(seed: int) -> None:
    rng = np.random.default_rng(seed)
    live = _live(rng, seen_fraction=rng.uniform(0.1, 0.9))
    for _ in range(4):
        segments = _segments(_random_q(rng))
        near = float(rng.uniform(0.02, 0.4))
        fast = unknown_near(live, segments, near)
        ref = unknown_near_reference(live, segments, near)
        np.testing.assert_array_equal(fast, ref)


def test_an_arm_outside_the_grid_has_no_unknown_shell() -> None:
    live = _live(np.random.default_rng(1), 0.0)
    far = tuple(a + np.array([10.0, 0.0, 0.0]) for a in _segments(np.zeros(5))[:2])
    segments = (far[0], far[1], _segments(np.zeros(5))[2])
    assert unknown_near(live, segments, NEAR_M).shape == (0, 3)
    assert unknown_near_reference(live, segments, NEAR_M).shape == (0, 3)


@pytest.fixture(scope="module")
def server() -> Iterator[viser.ViserServer]:
    srv = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield srv
    srv.stop()


def test_a_moving_arm_refreshes_the_shell_at_a_bounded_rate(server: viser.ViserServer) -> None:
    now = [0.0]
    layer = LiveMapLayer(server, 5.0, clock=lambda: now[0])
    live = _live(np.random.default_rng(2), 0.5)
    q = np.array(CFG.arm.named_poses["scan"], dtype=np.float64)
    refreshes = 0
    for _ in range(100):  # 1 s at 100 Hz, the base turning 0.01 rad per step
        q[0] += 0.01
        before = layer._refreshed_s
        layer.update(live, _segments(q))
        refreshes += layer._refreshed_s != before
        now[0] += 0.01
    assert refreshes == pytest.approx(1.0 / REFRESH_MIN_S, abs=1)
    assert layer.pending  # the last moves were not shown yet
    # at rest, once the interval has passed, the shell catches up with where the arm is
    now[0] += REFRESH_MIN_S
    layer.update(live, _segments(q))
    assert layer.unknown_count == len(unknown_near(live, _segments(q), NEAR_M)) > 0
    caught_up = layer._refreshed_s
    now[0] += 10.0
    layer.update(live, _segments(q))  # nothing moved, the map is the same: no recompute
    assert layer._refreshed_s == caught_up and not layer.pending
