"""The audience rules without a network: caps per role and per Janus server, spreading viewers
over servers, the direct fallback and what the state says, the low layer's size, secrets."""

from __future__ import annotations

from collections.abc import Iterator
from types import SimpleNamespace
from typing import Any

import pytest

from rigconsole.config import VideoConfig
from rigconsole.errors import Refused
from rigconsole.janus_config import JanusConfig, JanusServer
from rigconsole.video.janus import JanusRelay, Subscription
from rigconsole.video.layers import low_size
from rigconsole.video.service import VideoService


def _cfg(max_supervisors: int = 3, shares: tuple[int, ...] = (2, 5)) -> VideoConfig:
    servers = [
        JanusServer(url=f"http://janus-{i}.internal:8088/janus", max_viewers=share)
        for i, share in enumerate(shares)
    ]
    janus = JanusConfig(servers=servers, max_viewers={"operator": 1, "supervisor": max_supervisors})
    return VideoConfig(janus=janus)


def _relay(cfg: VideoConfig, up: tuple[bool, ...]) -> JanusRelay:
    relay = JanusRelay(cfg, SimpleNamespace(fanout=True), iter(range(1, 1000)).__next__)  # type: ignore[arg-type]
    for link, is_up in zip(relay.links, up, strict=True):
        link.state = "up" if is_up else "down"
        link.reason = None if is_up else "connection refused"
    return relay


def _watch(relay: JanusRelay, role: str, server: int) -> None:
    sub_id = len(relay.subs) + 1
    relay.subs[sub_id] = Subscription(sub_id, role, f"{role}:x", "high", relay.links[server], 0)


def test_past_the_role_cap_the_refusal_is_viewer_cap_saying_how_many_watch() -> None:
    relay = _relay(_cfg(max_supervisors=3), (True, True))
    for server in (0, 1, 1):
        _watch(relay, "supervisor", server)
    with pytest.raises(Refused) as err:
        relay._pick("supervisor")
    assert err.value.code == "viewer_cap" and "3 supervisor viewers already watch" in str(err.value)
    assert relay._pick("operator") is not None  # the operator's own cap is apart


def test_viewers_go_to_the_least_loaded_up_server_within_its_share() -> None:
    relay = _relay(_cfg(max_supervisors=50, shares=(2, 5)), (True, True))
    picked = []
    for _ in range(7):
        link = relay._pick("supervisor")
        picked.append(link.index)
        _watch(relay, "supervisor", link.index)
    assert picked.count(0) == 2 and picked.count(1) == 5
    with pytest.raises(Refused) as err:
        relay._pick("supervisor")
    assert err.value.code == "viewer_cap" and "every Janus server is full" in str(err.value)


def test_a_down_server_gets_no_viewers_and_none_up_is_janus_unavailable_with_reasons() -> None:
    relay = _relay(_cfg(), (False, True))
    assert {relay._pick("supervisor").index for _ in range(3)} == {1}
    relay = _relay(_cfg(), (False, False))
    with pytest.raises(Refused) as err:
        relay._pick("supervisor")
    assert err.value.code == "janus_unavailable" and "connection refused" in str(err.value)


class _NoCamera:
    def read(self, width: int, height: int) -> Any:
        raise AssertionError("nobody watches: the camera is never read")

    def close(self) -> None:
        pass


@pytest.fixture
def service() -> Iterator[VideoService]:
    svc = VideoService(_cfg(), _NoCamera())  # type: ignore[arg-type]
    try:
        yield svc
    finally:
        svc.pipeline.close()


def test_janus_down_the_state_says_so_and_direct_peers_have_their_per_role_cap(
    service: VideoService,
) -> None:
    assert service.route_for("supervisor") == "direct" and service.route_for("operator") == "direct"
    stats = service.stats()
    assert "Janus unreachable" in stats["notice"] and "at most 8 supervisors" in stats["notice"]
    assert stats["audience"]["route"] == {"operator": "direct", "supervisor": "direct"}
    cap = service.cfg.max_viewers_per_role["supervisor"]
    for i in range(cap):
        service.peers[i] = SimpleNamespace(role="supervisor")  # type: ignore[assignment]
    with pytest.raises(Refused) as err:
        service._admit_direct("supervisor")
    assert err.value.code == "viewer_cap" and f"at most {cap}" in str(err.value)
    service._admit_direct("operator")  # operators are counted apart
    service.peers.clear()


def test_supervisors_route_through_janus_once_a_server_is_up_and_the_operator_stays_direct(
    service: VideoService,
) -> None:
    assert service.janus is not None
    service.janus.links[1].state = "up"
    assert service.route_for("supervisor") == "janus" and service.route_for("operator") == "direct"
    assert service.stats()["notice"] is None


def test_the_low_layer_keeps_the_aspect_ratio_and_room_for_the_capture_stamp() -> None:
    assert low_size(800, 600, 512) == (512, 384)
    assert low_size(1280, 720, 512) == (512, 288)
    assert low_size(640, 480, 800) == (640, 480)  # never wider than the source
    w, h = low_size(1281, 721, 513)
    assert w % 2 == 0 and h % 2 == 0 and w >= 512


def test_janus_secrets_never_appear_in_a_config_dump() -> None:
    server = JanusServer(
        url="http://j:8088/janus",
        api_secret="api-secret-x",  # type: ignore[arg-type]
        admin_key="admin-key-x",  # type: ignore[arg-type]
        room_secret="room-secret-x",  # type: ignore[arg-type]
        room_pin="room-pin-x",  # type: ignore[arg-type]
    )
    text = VideoConfig(janus=JanusConfig(servers=[server])).model_dump_json()
    assert not any(
        s in text for s in ("api-secret-x", "admin-key-x", "room-secret-x", "room-pin-x")
    )
    assert server.api_secret.get_secret_value() == "api-secret-x"


def test_janus_caps_need_both_roles() -> None:
    with pytest.raises(ValueError, match="both roles"):
        JanusConfig(max_viewers={"supervisor": 3})  # type: ignore[dict-item]


def test_a_viewer_connected_while_its_answer_is_in_flight_stays_connected() -> None:
    """Janus's webrtcup can arrive before the answer's request returns; the subscription must
    then stay "connected" (else the connect deadline would end a watching viewer)."""
    import asyncio

    relay = _relay(_cfg(), (True, True))

    class _Session:
        async def message(self, handle: int, body: Any, jsep: Any = None) -> Any:
            relay._on_event(1, {"janus": "webrtcup", "sender": handle})
            return {}, None

        async def trickle_done(self, handle: int) -> None:
            return None

    link = relay.links[0]
    link.session = _Session()  # type: ignore[assignment]
    relay.subs[1] = Subscription(1, "supervisor", "supervisor:x", "high", link, 7)
    asyncio.run(relay.answer(1, "supervisor:x", "v=0"))
    assert relay.subs[1].state == "connected"
