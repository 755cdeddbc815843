"""The teleop session on a guarded servo loop with a manual clock: deadman, watchdog, refusals."""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from rigconsole.api.auth import Role
from rigconsole.api.teleop import TeleopSession
from rigconsole.control.commands import Mode, ServoStatus
from rigconsole.control.lease import ControlLease
from support.guarded import Guarded, make_guarded


class Events:
    def __init__(self) -> None:
        self.kinds: list[str] = []

    def post(self, kind: str, _message: str, **_kw: Any) -> None:
        self.kinds.append(kind)


class FakeRig:
    """api/teleop.py's TeleopRig over a guarded servo loop (no core process, manual clock)."""

    def __init__(self, g: Guarded) -> None:
        self.g = g
        self.frames: list[str] = []
        self.cfg = g.cfg
        self.clock = g.clock
        self.events = Events()
        self.lease = ControlLease(g.cfg.teleop, g.clock, lambda k, m, d: self.events.post(k, m))
        self.ptu_limits_rad = (-2.77, 2.77, -0.81, 0.52)
        self.scan_hold: int | None = None  # no scan running

    @property
    def mode(self) -> Mode:
        return self.g.loop.mode

    def velocity(
        self,
        mode: Mode,
        velocity: Any,
        *,
        hold_s: float | None,
        source: str,
        seq: int = 0,
        frame: str = "base",
    ) -> float:
        self.frames.append(frame)  # the jog frame the page sent (the core resolves it)
        cmd = self.g.loop.command_velocity(mode, velocity, hold_s=hold_s, source=source, seq=seq)
        return cmd.expires_at_s

    def command_stop(self, source: str) -> None:
        self.g.loop.command_stop(source)

    def set_mode(self, mode: Mode) -> None:
        self.g.loop.set_mode(mode)


def rig_for(g: Guarded) -> FakeRig:
    return FakeRig(g)


class Pad:
    """Builds client messages with increasing seq, as the page does."""

    def __init__(self) -> None:
        self.seq = 0

    def __call__(self, kind: str, **fields: Any) -> str:
        self.seq += 1
        return json.dumps({"v": 1, "type": kind, "seq": self.seq, "t_client_ms": 0.0, **fields})

    def command(self, axes: list[float], deadman: bool = True, mode: str = "joint") -> str:
        return self("command", deadman=deadman, mode=mode, axes=axes)


def setup() -> tuple[Guarded, TeleopSession, Pad]:
    g = make_guarded(None)
    g.guard.set_unmapped(True, by="test")  # no map: the operator's held acknowledgement
    s = TeleopSession(rig_for(g), Role.OPERATOR, "alice")
    s.open()
    return g, s, Pad()


def test_deadman_held_with_a_deflected_stick_moves_the_base() -> None:
    g, s, pad = setup()
    q0 = g.arm.read_joints().copy()
    for _ in range(30):
        assert s.handle(pad.command([0.5, 0, 0, 0, 0])) == []
        g.tick()
    assert g.arm.read_joints()[0] > q0[0] + 0.01
    assert np.allclose(g.arm.read_joints()[1:], q0[1:], atol=1e-9)


def test_stick_without_the_deadman_never_moves_the_arm() -> None:
    g, s, pad = setup()
    q0 = g.arm.read_joints().copy()
    for _ in range(30):
        s.handle(pad.command([1, 1, 1, 1, 1], deadman=False))
        g.tick()
    assert np.array_equal(g.arm.read_joints(), q0)


def test_releasing_the_deadman_stops_at_once_not_at_the_timeout() -> None:
    g, s, pad = setup()
    for _ in range(30):
        s.handle(pad.command([1, 0, 0, 0, 0]))
        g.tick()
    s.handle(pad.command([1, 0, 0, 0, 0], deadman=False))
    g.tick()
    assert g.loop.snapshot().status is ServoStatus.STOPPING
    g.tick(20)  # 0.6 rad/s at 4 rad/s^2: 0.15 s
    assert not np.any(g.loop.snapshot().setpoint_qd_rad_s)


def test_watchdog_stops_the_arm_when_commands_stop_and_needs_a_fresh_deadman_command() -> None:
    g, s, pad = setup()
    for _ in range(30):
        s.handle(pad.command([1, 0, 0, 0, 0]))
        g.tick()
    timeout_ticks = round(g.cfg.servo.command_timeout_s / g.dt)
    g.tick(timeout_ticks + 1)
    assert g.loop.snapshot().status is ServoStatus.STALE
    g.tick(16)
    assert not np.any(g.loop.snapshot().setpoint_qd_rad_s)
    q_stop = g.loop.snapshot().setpoint_q_rad.copy()
    s.handle(pad.command([1, 0, 0, 0, 0], deadman=False))  # fresh, but no deadman: stays
    g.tick(5)
    assert np.array_equal(g.loop.snapshot().setpoint_q_rad, q_stop)
    s.handle(pad.command([1, 0, 0, 0, 0]))
    g.tick(3)
    assert g.loop.snapshot().setpoint_q_rad[0] > q_stop[0]


def test_malformed_and_out_of_range_messages_get_an_error_and_change_nothing() -> None:
    g, s, pad = setup()
    bad = [
        "not json",
        "[1, 2]",
        json.dumps({"v": 2, "type": "command", "seq": 99, "t_client_ms": 0}),
        pad.command([2.0, 0, 0, 0, 0]),  # out of range
        pad.command([0, 0, 0, 0]),  # four axes
        pad("command", deadman=True, mode="polar", axes=[0, 0, 0, 0, 0]),
        pad("teleport", x=1),
        pad("command", deadman=True, mode="joint", axes=[0.1, 0, 0, 0, 0], extra=1),
        '{"v": 1, "type": "command", "seq": 500, "t_client_ms": 0, "deadman": true, '
        '"mode": "joint", "axes": [NaN, 0, 0, 0, 0]}',
        pad("ptu", pan_rad=4.0, tilt_rad=0.0),  # beyond the PTU limits
        "x" * 5000,
    ]
    for text in bad:
        replies = s.handle(text)
        assert len(replies) == 1 and replies[0]["type"] == "error", text[:40]
        assert replies[0]["v"] == 1 and replies[0]["code"]
    assert g.loop.current_command() is None and s.ptu_target is None
    assert s.handle(pad("ping"))[0]["type"] == "pong"  # still serving


def test_sequence_numbers_must_increase() -> None:
    _, s, pad = setup()
    s.handle(pad("ping"))
    pad.seq -= 1
    reply = s.handle(pad("ping"))
    assert reply[0]["code"] == "stale_seq"


def test_supervisor_session_cannot_command_or_take_the_lease() -> None:
    g, _, pad = setup()
    sup = TeleopSession(rig_for(g), Role.SUPERVISOR, "sue")
    sup.open()
    assert sup.handle(pad.command([1, 0, 0, 0, 0]))[0]["code"] == "read_only"
    assert sup.handle(pad("lease", action="request"))[0]["code"] == "read_only"
    assert sup.handle(pad("stop"))[0]["code"] == "read_only"
    g.tick(5)
    assert g.loop.current_command() is None


def test_non_holder_commands_are_refused_naming_the_holder_but_stop_is_honoured() -> None:
    g, s, pad = setup()
    other = TeleopSession(s.rig, Role.OPERATOR, "bob")
    other.open()
    reply = other.handle(pad.command([1, 0, 0, 0, 0]))
    assert reply[0]["code"] == "not_holder" and "alice" in reply[0]["detail"]
    assert other.handle(pad.command([1, 0, 0, 0, 0])) == []  # repeated: quiet, still refused
    assert g.loop.current_command() is None
    assert other.handle(pad("stop", reason="bob saw something"))[0]["type"] == "ack"
    assert g.loop.current_command() is not None


def test_holder_disconnect_stops_the_arm_and_passes_the_lease() -> None:
    g, s, pad = setup()
    other = TeleopSession(s.rig, Role.OPERATOR, "bob")
    other.open()
    assert other.handle(pad("lease", action="request"))[0]["detail"] == "pending"
    for _ in range(20):
        s.handle(pad.command([1, 0, 0, 0, 0]))
        g.tick()
    s.close()
    g.tick()
    assert g.loop.snapshot().status is ServoStatus.STOPPING
    assert s.rig.lease.holds(other.client_id)
    assert "teleop_disconnect" in s.rig.events.kinds


def test_hello_names_the_lease_holder_for_everyone() -> None:
    _, s, pad = setup()
    assert s.handle(pad("hello", label="alice on deck 2"))[0]["type"] == "ack"
    assert s.rig.lease.describe()["holder"] == "alice on deck 2"
    assert s.handle(pad("hello", label="<script>"))[0]["code"] == "invalid"
