"""The control lease: one holder, takeover requests, passing on disconnect/stale, events."""

from __future__ import annotations

import pytest

from rigconsole.clock import ManualClock
from rigconsole.control.lease import ControlLease
from rigconsole.errors import Conflict
from rigconsole.operator_config import TeleopConfig

CFG = TeleopConfig(lease_stale_s=3.0, takeover_timeout_s=10.0)


def make() -> tuple[ControlLease, ManualClock, list[tuple[str, dict[str, object]]]]:
    clock = ManualClock()
    events: list[tuple[str, dict[str, object]]] = []
    lease = ControlLease(CFG, clock, lambda kind, _msg, data: events.append((kind, data)))
    return lease, clock, events


def test_first_operator_connection_takes_the_free_lease_and_the_second_is_read_only() -> None:
    lease, _, events = make()
    assert lease.join("a", "alice") is True
    assert lease.join("b", "bob") is False
    assert lease.holds("a") and not lease.holds("b")
    with pytest.raises(Conflict, match="held by alice"):
        lease.check("b")
    lease.check("a")
    assert [k for k, _ in events] == ["lease_acquired"]


def test_rest_caller_is_allowed_when_nobody_holds_the_lease() -> None:
    lease, _, _ = make()
    lease.check(None)  # no WS connection at all: REST operators command as before
    lease.join("a", "alice")
    with pytest.raises(Conflict):
        lease.check(None)


def test_holder_can_refuse_a_takeover_and_keeps_control() -> None:
    lease, _, events = make()
    lease.join("a", "alice")
    lease.join("b", "bob")
    assert lease.request("b") == "pending"
    assert lease.describe("a")["request"]["from"] == "bob"
    with pytest.raises(Conflict):
        lease.answer("b", True)  # only the holder answers
    lease.answer("a", False)
    assert lease.holds("a")
    assert lease.describe()["request"] is None
    assert [k for k, _ in events][-2:] == ["lease_request", "lease_refused"]


def test_holder_accepting_a_takeover_passes_the_lease() -> None:
    lease, _, events = make()
    lease.join("a", "alice")
    lease.join("b", "bob")
    lease.request("b")
    lease.answer("a", True)
    assert lease.holds("b") and not lease.holds("a")
    assert events[-1] == (
        "lease_acquired",
        {"holder": "bob", "previous": "alice", "reason": "handed over"},
    )


def test_lease_passes_to_the_requester_when_the_holder_disconnects() -> None:
    lease, _, events = make()
    lease.join("a", "alice")
    lease.join("b", "bob")
    lease.request("b")
    lease.leave("a")
    assert lease.holds("b")
    kinds = [k for k, _ in events]
    assert kinds[-2:] == ["lease_released", "lease_acquired"]
    assert events[-2][1]["reason"] == "disconnected"


def test_silent_holder_goes_stale_and_loses_the_lease() -> None:
    lease, clock, events = make()
    lease.join("a", "alice")
    lease.join("b", "bob")
    clock.advance(2.0)
    lease.touch("b")
    assert lease.holds("a")
    clock.advance(1.5)  # alice silent for 3.5 s > 3 s
    lease.touch("b")
    assert not lease.holds("a")
    assert lease.describe()["holder"] is None
    assert events[-1][1]["reason"] == "stale"
    assert lease.request("b") == "granted"


def test_unanswered_takeover_passes_unless_the_holder_is_driving() -> None:
    lease, clock, _ = make()
    lease.join("a", "alice")
    lease.join("b", "bob")
    lease.request("b")
    for _ in range(11):  # alice keeps driving: she keeps control
        clock.advance(1.0)
        lease.touch("a", motion=True)
        lease.touch("b")
    assert lease.holds("a")
    assert lease.describe()["request"] is None  # refused: "holder driving"
    lease.request("b")
    for _ in range(11):  # alice connected but idle: the request passes
        clock.advance(1.0)
        lease.touch("a")
        lease.touch("b")
    assert lease.holds("b")


def test_released_lease_is_free_for_the_next_request() -> None:
    lease, _, _ = make()
    lease.join("a", "alice")
    lease.join("b", "bob")
    lease.release("a")
    assert lease.describe()["holder"] is None
    assert lease.request("b") == "granted"
    assert lease.request("b") == "holder"
    with pytest.raises(Conflict):
        lease.request("stranger")


def test_stale_holder_that_comes_back_resumes_control_when_nobody_else_asked() -> None:
    lease, clock, events = make()
    lease.join("a", "alice")
    lease.join("b", "bob")
    clock.advance(3.5)
    lease.touch("b")
    assert not lease.holds("a")
    lease.touch("a")  # alice's page was only frozen: it gets control back
    assert lease.holds("a")
    assert events[-1][1]["reason"] == "resumed after going stale"
    clock.advance(3.5)
    lease.touch("b")
    lease.request("b")  # bob takes the free lease first: alice stays read-only
    lease.touch("a")
    assert lease.holds("b") and not lease.holds("a")
