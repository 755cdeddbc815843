"""Stereo video over WebRTC against a live console on loopback, watched by aiortc clients."""

from __future__ import annotations

import asyncio
import itertools
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from rigconsole.video.receiver import StereoReceiver
from support.app import FAST_SIM, OP, OPERATOR, SUP, SUPERVISOR, settings
from support.browser import live_server


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, Any]]:
    with live_server(settings(tmp_path_factory.mktemp("video"))) as (url, app):
        yield url, app


def _run(coro: Any) -> Any:
    return asyncio.run(asyncio.wait_for(coro, timeout=60))


def test_aiortc_client_receives_both_eyes_with_increasing_capture_stamps(server: Any) -> None:
    url, _ = server

    async def watch() -> StereoReceiver:
        rx = StereoReceiver(url, SUPERVISOR)  # supervisors watch too
        await rx.start()
        await rx.wait_frames(20)
        await rx.close()
        return rx

    rx = _run(watch())
    for eye in (0, 1):
        frames = [f for f in rx.frames if f.eye == eye]
        counters = [f.counter for f in frames]
        assert counters == sorted(counters) and len(set(counters)) == len(counters)
        assert all(b.pts > a.pts for a, b in itertools.pairwise(frames))
        assert all(0 <= f.latency_s < 1.0 for f in frames)
        assert {(f.width, f.height) for f in frames} == {(800, 600)}  # the default preset
    # the pair stays in step: the same counters reach both eyes
    left = {f.counter for f in rx.frames if f.eye == 0}
    right = {f.counter for f in rx.frames if f.eye == 1}
    assert len(left & right) >= 15


def test_preset_switch_mid_stream_changes_both_eyes_resolution(server: Any) -> None:
    url, _ = server

    async def switch() -> list[tuple[int, int, int]]:
        rx = StereoReceiver(url, OPERATOR, preset="640x480")
        await rx.start()
        await rx.wait_frames(5)
        async with httpx.AsyncClient(base_url=url) as http:
            r = await http.put("/api/video/preset", json={"preset": "1280x720"}, headers=OP)
            assert r.status_code == 200 and r.json()["preset"] == "1280x720"
        await rx.wait_frames(10)
        await rx.close()
        return [(f.eye, f.width, f.height) for f in rx.frames]

    seen = _run(switch())
    for eye in (0, 1):
        sizes = [(w, h) for e, w, h in seen if e == eye]
        assert sizes[0] == (640, 480) and sizes[-1] == (1280, 720)
    with httpx.Client(base_url=url) as http:  # back to the default for the other tests
        assert http.put("/api/video/preset", json={"preset": "800x600"}, headers=OP).is_success


def _server_counts(app: Any) -> dict[str, int]:
    video = app.state.video
    loop = video.loop
    tasks = asyncio.run_coroutine_threadsafe(_count_tasks(), loop).result(5) if loop else 0
    return {
        "peers": len(video.peers),
        "subscribers": video.pipeline.subscriber_count,
        "tasks": tasks,
        "threads": threading.active_count(),
    }


async def _count_tasks() -> int:
    return len(asyncio.all_tasks())


def _task_names(app: Any) -> list[str]:
    async def names() -> list[str]:
        return sorted(repr(t.get_coro()) for t in asyncio.all_tasks())

    return asyncio.run_coroutine_threadsafe(names(), app.state.video.loop).result(5)


def test_reconnect_loop_frees_peers_senders_and_tasks(server: Any) -> None:
    url, app = server

    async def once() -> None:
        rx = StereoReceiver(url, OPERATOR)
        await rx.start()
        await rx.wait_frames(3)
        await rx.close()

    async def settle(expected_peers: int) -> None:
        for _ in range(200):
            if len(app.state.video.peers) == expected_peers:
                return
            await asyncio.sleep(0.025)

    _run(once())
    _run(settle(0))
    before = _server_counts(app)
    for _ in range(4):
        _run(once())
    _run(settle(0))
    after = _server_counts(app)
    for _ in range(100):  # an HTTP connection's task may still be finishing: let it
        if after["tasks"] <= before["tasks"]:
            break
        time.sleep(0.05)
        after = _server_counts(app)
    assert after["peers"] == 0 and after["subscribers"] == 0
    assert after["tasks"] <= before["tasks"], _task_names(app)
    assert after["threads"] <= before["threads"] + 1


def test_offer_rules_typed_errors(server: Any) -> None:
    url, _ = server
    with httpx.Client(base_url=url) as http:
        offer = {"sdp": "v=0\r\n", "type": "offer"}
        assert http.post("/api/webrtc/offer", json=offer).status_code == 401
        assert http.post("/api/webrtc/offer", json=offer, headers=OP).status_code == 422
        bad_type = {"sdp": "v=0", "type": "answer"}
        assert http.post("/api/webrtc/offer", json=bad_type, headers=OP).status_code == 422
        bad_preset = {"sdp": "v=0", "type": "offer", "preset": "1920x1080"}
        assert http.post("/api/webrtc/offer", json=bad_preset, headers=OP).status_code == 422
        r = http.put("/api/video/preset", json={"preset": "640x480"}, headers=SUP)
        assert r.status_code == 403  # supervisors watch; they do not change the stream
        assert http.put("/api/video/preset", json={"preset": "1x1"}, headers=OP).status_code == 422
        stats = {"id": 999_999, "fps": 30, "fps_min": 20}
        assert http.post("/api/video/stats", json=stats, headers=SUP).status_code == 409


def test_one_video_mline_is_refused_with_422(server: Any) -> None:
    url, _ = server

    async def offer_one() -> int:
        from aiortc import RTCPeerConnection

        pc = RTCPeerConnection()
        pc.addTransceiver("video", direction="recvonly")
        await pc.setLocalDescription(await pc.createOffer())
        async with httpx.AsyncClient(base_url=url) as http:
            body = {"sdp": pc.localDescription.sdp, "type": "offer"}
            r = await http.post("/api/webrtc/offer", json=body, headers=OP)
        await pc.close()
        return r.status_code

    assert _run(offer_one()) == 422


def test_state_carries_live_video_figures_and_page_stats(server: Any) -> None:
    url, _ = server

    async def watch() -> dict[str, Any]:
        rx = StereoReceiver(url, OPERATOR)
        await rx.start()
        await rx.wait_frames(40)
        async with httpx.AsyncClient(base_url=url) as http:
            report = {"id": rx.peer_id, "fps": 29.5, "fps_min": 27.0, "latency_ms": 48.0}
            assert (await http.post("/api/video/stats", json=report, headers=OP)).status_code == 204
            state: dict[str, Any] = (await http.get("/api/state", headers=SUP)).json()
        await rx.close()
        return state

    video = _run(watch())["video"]
    assert video["viewers"] >= 1 and video["preset"] == "800x600" and video["fanout"] is True
    assert video["fps"] > 5 and video["mbps_per_eye"] > 0 and video["encode_ms"] > 0
    assert video["latency_ms"] == 48.0
    assert any(c.get("fps_min") == 27.0 for c in video["clients"])


def test_video_off_setting_refuses_offers_and_state_is_null(tmp_path: Path) -> None:
    from fastapi.testclient import TestClient

    from rigconsole.app import create_app

    app = create_app(settings(tmp_path).model_copy(update={"video": False}))
    with TestClient(app) as client:
        r = client.post("/api/webrtc/offer", json={"sdp": "v=0", "type": "offer"}, headers=OP)
        assert r.status_code == 409
        assert client.get("/api/state", headers=OP).json()["video"] is None


def test_without_fanout_the_video_figures_are_served_with_the_rate_unknown(tmp_path: Path) -> None:
    """Fan-out off (each viewer's sender encodes for itself): the bytes per eye are not counted
    centrally, and /api/video and /api/state said so with null, which their schema refused:
    both answered 500 as soon as a viewer watched (found by ``rigconsole bench video``)."""
    cfg = tmp_path / "no-fanout.toml"
    cfg.write_text(FAST_SIM.read_text() + "\n[video]\nfanout = false\n")
    with live_server(settings(tmp_path, config_file=cfg)) as (url, _app):

        async def watch() -> tuple[httpx.Response, httpx.Response]:
            rx = StereoReceiver(url, OPERATOR)
            await rx.start()
            await rx.wait_frames(20)
            async with httpx.AsyncClient(base_url=url, headers=SUP) as http:
                video, state = await http.get("/api/video"), await http.get("/api/state")
            await rx.close()
            return video, state

        video, state = _run(watch())
    assert video.status_code == 200, video.text
    assert state.status_code == 200, state.text
    figures = state.json()["video"]
    assert figures["fanout"] is False and figures["viewers"] >= 1 and figures["fps"] > 0
    assert figures["mbps_per_eye"] is None and video.json()["mbps_per_eye"] is None
