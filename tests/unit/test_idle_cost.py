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


def _polled(busy: list[bool], now: list[float]):  # type: ignore[no-untyped-def]
    from types import SimpleNamespace

    from rigconsole.core.devices import PolledDevices

    ptu = SimpleNamespace(move_to=lambda p, t: (p, t), set_speed=lambda p, t: (p, t),
                          read_position=lambda: (0.0, 0.0))  # fmt: skip
    devices = SimpleNamespace(ptu=ptu)
    return PolledDevices(CFG, devices, lambda *a: None, busy=lambda: busy[0],  # type: ignore[arg-type]
                         clock=lambda: now[0])  # fmt: skip


def _reads_per_second(polled, now: list[float], seconds: float = 2.0) -> float:  # type: ignore[no-untyped-def]
    from rigconsole.core.devices import POLL_PERIOD_S

    reads = 0
    for _ in range(round(seconds / POLL_PERIOD_S)):
        now[0] += POLL_PERIOD_S
        if polled.read_due():
            polled._last_read_s = now[0]
            reads += 1
    return reads / seconds


def test_the_devices_are_read_at_full_rate_while_anything_moves_and_slower_at_rest() -> None:
    from rigconsole.core.devices import ACTIVE_HOLD_S, IDLE_POLL_PERIOD_S, POLL_PERIOD_S

    busy, now = [False], [100.0]
    polled = _polled(busy, now)
    assert _reads_per_second(polled, now) == 1.0 / IDLE_POLL_PERIOD_S  # at rest
    busy[0] = True  # the arm moves, homes, scans or runs a plan
    assert _reads_per_second(polled, now) == 1.0 / POLL_PERIOD_S
    busy[0] = False
    polled.ptu_move(0.1, 0.0)  # a PTU command: full rate while it may still be moving
    assert _reads_per_second(polled, now, ACTIVE_HOLD_S - 0.5) == 1.0 / POLL_PERIOD_S
    now[0] += 1.0
    assert _reads_per_second(polled, now) == 1.0 / IDLE_POLL_PERIOD_S


class _AlwaysIntegrating:
    """The simulated arm without its rest shortcut: it integrates on every call."""

    def __init__(self, arm) -> None:  # type: ignore[no-untyped-def]
        self.arm = arm

    def __getattr__(self, name: str):  # type: ignore[no-untyped-def]
        self.arm._moving = True
        return getattr(self.arm, name)


def test_the_simulated_arms_rest_shortcut_moves_it_exactly_as_full_integration() -> None:
    from rigconsole.sim.arm import SimArm

    clock = ManualClock()
    fast = SimArm(CFG.arm, clock)
    slow = _AlwaysIntegrating(SimArm(CFG.arm, clock))
    for arm in (fast, slow):
        arm.initialize()
        arm.home()
    rng = np.random.default_rng(3)
    q = fast.read_joints()
    for step in range(600):
        if step % 100 < 40:  # moves, then rests at the same setpoint
            q = q + rng.uniform(-0.01, 0.01, 5)
        for arm in (fast, slow):
            arm.send_setpoint(q)
        if step % 150 == 149:
            fast.stop()
            slow.stop()
        clock.advance(0.01)
        np.testing.assert_array_equal(fast.read_joints(), slow.read_joints())
        np.testing.assert_array_equal(fast.read_velocity(), slow.read_velocity())
    assert not fast._moving  # it came to rest and now skips the integration
