"""An idle console is cheap, and nothing it skips changes a decision: the guard's check of an
arm at rest is reused only while the arm, the world and the params are the same; the servo
step's rest shortcut equals the general step; the core publishes every change on the tick it
happens and, at rest, refreshes the state every ``rest_period_s``."""

from __future__ import annotations

import numpy as np

from rigconsole.clock import ManualClock
from rigconsole.control.guard import GuardStatus
from rigconsole.control.servo import ServoParams, ServoState, propose, propose_general
from rigconsole.core.publish_gate import PublishGate
from support.guarded import CFG, make_guarded, wall_points

SCAN = np.array(CFG.arm.named_poses["scan"])


def test_the_guard_check_at_rest_equals_a_fresh_check_and_follows_a_new_map() -> None:
    g = make_guarded(wall_points(0.9))
    g.tick(5)
    rest = ServoState(g.arm.read_joints(), np.zeros(5))
    cached = g.guard.check_path(rest.q_rad, rest, g.loop.params)
    assert g.guard.check_path(rest.q_rad, rest, g.loop.params) is cached  # reused at rest
    assert cached == g.guard._check_path(rest.q_rad, rest, g.loop.params)  # = uncached
    far = g.guard.report()
    assert far is not None and far.status is GuardStatus.CLEAR
    # a map close to the arm arrives while it rests: the next tick sees it
    tcp_x = float(g.kin.tcp_m(rest.q_rad)[0])
    g.holder.rebuild(wall_points(tcp_x + 0.02))
    g.tick()
    near = g.guard.report()
    assert near is not None and near.clearance_m is not None
    assert far.clearance_m is None or near.clearance_m < far.clearance_m - 0.05
    assert near.status is GuardStatus.STOPPED
    fresh = g.guard._check_path(rest.q_rad, rest, g.loop.params)
    assert g.guard.check_path(rest.q_rad, rest, g.loop.params) == fresh


def test_the_guard_check_at_rest_is_not_reused_for_another_pose() -> None:
    g = make_guarded(wall_points(0.7))
    p = g.loop.params
    a = ServoState(SCAN.copy(), np.zeros(5))
    b = ServoState(SCAN + np.array([0.3, 0, 0, 0, 0]), np.zeros(5))
    ca = g.guard.check_path(a.q_rad, a, p)
    cb = g.guard.check_path(b.q_rad, b, p)
    assert cb == g.guard._check_path(b.q_rad, b, p)
    assert cb != ca


def test_the_rest_shortcut_of_the_servo_step_equals_the_general_step() -> None:
    p = ServoParams.from_config(CFG.arm, CFG.servo)
    rng = np.random.default_rng(7)
    zero = np.zeros(5)
    for _ in range(50):
        q = rng.uniform(p.q_min_rad - 0.05, p.q_max_rad + 0.05)  # some outside the limits
        state = ServoState(q, zero.copy())
        fast, fast_limit = propose(state, zero, p)
        slow, slow_limit = propose_general(state, zero, p)
        np.testing.assert_array_equal(fast.q_rad, slow.q_rad)
        np.testing.assert_array_equal(fast.qd_rad_s, slow.qd_rad_s)
        assert fast.status is slow.status and fast_limit == slow_limit


def test_the_publish_gate_publishes_every_change_and_refreshes_at_rest() -> None:
    clock = ManualClock()
    gate = PublishGate(0.1, clock.now)
    published = []
    for tick in range(60):
        clock.advance(0.01)
        signature = ("moving", tick) if tick < 10 else ("rest",)
        if tick == 40:
            signature = ("request handled",)
        published.append(gate.due(signature))
    assert all(published[:11])  # every tick while anything changes, and the first at rest
    assert published[40] and published[41]  # a change, then rest again
    at_rest = [i for i in range(11, 60) if published[i] and i not in (40, 41)]
    gaps = np.diff([10, *at_rest])
    assert len(at_rest) >= 3 and all(9 <= gap <= 11 for gap in gaps[:2])
