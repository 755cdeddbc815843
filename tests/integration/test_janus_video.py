"""Video through a real Janus on loopback (Debian's janus, config files written by the test):
supervisors subscribe from Janus through the console's relay, the console keeps one upstream
per eye per layer whatever the audience, secrets never reach a page, caps refuse clearly, and
with Janus gone the console says so and serves direct peers."""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from rigconsole.bench.audience_watchers import WatchPlan, watch_in_process
from rigconsole.bench.janus_proc import LocalJanus, janus_binary, local_janus
from rigconsole.video.janus_api import JanusSession
from rigconsole.video.receiver import StereoReceiver
from support.app import OP, OPERATOR, SUP, SUPERVISOR, settings
from support.browser import live_server

# a real Janus, a console and ten subscribers on two shared cores: generous, never tight
pytestmark = [
    pytest.mark.timeout(600),
    pytest.mark.skipif(
        janus_binary() is None,
        reason="janus is not installed (tools/test.sh installs it: apt-get install janus)",
    ),
]
SUPERVISOR_CAP = 14  # 10 aiortc + 1 Chromium + the cap test's own


def _config(janus: LocalJanus, path: Path) -> Path:
    s = janus.secrets
    path.write_text(
        f"""[video.janus]
retry_period_s = 0.5
[video.janus.max_viewers]
operator = 2
supervisor = {SUPERVISOR_CAP}
[[video.janus.servers]]
url = "{janus.url}"
api_secret = "{s.api_secret}"
admin_key = "{s.admin_key}"
room = 4242
room_secret = "{s.room_secret}"
room_pin = "{s.room_pin}"
"""
    )
    return path


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, Any, LocalJanus]]:
    tmp = tmp_path_factory.mktemp("janus")
    with local_janus(tmp / "janus") as janus:
        quiet = settings(tmp, config_file=_config(janus, tmp / "janus.toml"))
        with live_server(quiet.model_copy(update={"viz": False})) as (url, app):
            _wait(lambda: _video(url)["janus"]["up"], 60, "the console never published to Janus")
            yield url, app, janus


def _video(url: str, headers: dict[str, str] = SUP) -> dict[str, Any]:
    return httpx.get(f"{url}/api/video", headers=headers, timeout=60).json()  # type: ignore[no-any-return]


def _wait(predicate: Any, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(what)
        time.sleep(0.2)


def _run(coro: Any, timeout_s: float = 120) -> Any:
    return asyncio.run(asyncio.wait_for(coro, timeout=timeout_s))


async def _participants(janus: LocalJanus) -> list[dict[str, Any]]:
    session = JanusSession(janus.url, janus.secrets.api_secret, 5.0)
    await session.create()
    try:
        handle = await session.attach()
        data = await session.request(handle, {"request": "listparticipants", "room": 4242})
        return list(data["participants"])
    finally:
        await session.close()


def test_ten_janus_subscribers_get_both_eyes_while_the_console_sends_one_upstream_per_eye(
    rig: Any,
) -> None:
    url, app, janus = rig
    video = app.state.video
    link = video.janus.links[0]
    encoded_before = [enc.frames for enc in video.pipeline.encoders]
    pairs_before = video.pipeline.counter
    # ten subscribers in a process of their own, half on each layer; the first two decode and
    # read the capture stamps, the others count whole encoded frames per eye
    layers = ["high", "low"] * 5
    plan = WatchPlan(url, SUPERVISOR, "janus", layers, decoding=2, timeout_s=240)
    proc, out, _ = watch_in_process(plan)
    report = out.get(timeout=400)
    proc.join(timeout=30)
    participants = _run(_participants(janus))
    assert "error" not in report and report["errors"] == [], report
    subs = report["subscribers"]
    assert len(subs) == 10 and all(min(s["frames_per_eye"]) >= 10 for s in subs), subs
    for sub, size in ((subs[0], (800, 600)), (subs[1], (512, 384))):
        assert sub["eyes_seen"] == [0, 1] and [tuple(s) for s in sub["sizes"]] == [size]
        assert sub["latencies_ms"] and min(sub["latencies_ms"]) >= 0  # stamps read, in order
    # the audience is counted, and it costs the console nothing per viewer: one publisher in
    # the room, one track per eye per layer, no direct peer, the same two pipeline consumers
    seen = report["video"]
    assert seen["audience"]["janus"]["supervisor"] == 10 and seen["audience"]["watching"] == 10
    assert [p.get("publisher") for p in participants] == [True]
    assert seen["janus"]["servers"][0]["upstream_tracks"] == {"left": 2, "right": 2}
    assert seen["janus"]["servers"][0]["watching"] == {"high": 5, "low": 5}
    assert len(video.peers) == 0 and link.pc is not None and len(link.pc.getTransceivers()) == 4
    # each eye was encoded once per frame pair for everyone (not once per viewer)
    pairs = (video.pipeline.counter - pairs_before) % 65536
    encoded = [e.frames - b for e, b in zip(video.pipeline.encoders, encoded_before, strict=True)]
    assert pairs > 0 and all(abs(n - pairs) <= 1 for n in encoded)  # the thread runs on
    _wait(lambda: _video(url)["audience"]["watching"] == 0, 30, "subscriptions not ended")
    assert video.pipeline.subscriber_count == 0  # nobody watches: nothing is encoded


def test_janus_secrets_and_address_never_reach_a_page(rig: Any) -> None:
    url, _, janus = rig
    s = janus.secrets
    secrets = [s.api_secret, s.admin_key, s.room_secret, s.room_pin, janus.url.split("//")[1]]
    with httpx.Client(base_url=url, timeout=120) as http:  # /openapi.json is built on first use
        offer = http.post("/api/janus/subscribe", json={"layer": "high"}, headers=SUP)
        assert offer.status_code == 201, offer.text
        texts = [
            offer.text,
            http.get("/api/video", headers=SUP).text,
            http.get("/api/state", headers=SUP).text,
            http.get("/openapi.json").text,
            http.get("/api/console/config", headers=SUP).text,
        ]
        sub_id = offer.json()["id"]
        assert http.delete(f"/api/janus/subscriptions/{sub_id}", headers=SUP).status_code == 204
    for text in texts:
        for secret in secrets:
            assert secret not in text


def test_per_role_cap_refuses_with_viewer_cap_naming_how_many_watch(rig: Any) -> None:
    url, _, _ = rig
    with httpx.Client(base_url=url, timeout=10) as http:
        taken: list[tuple[dict[str, str], int]] = []
        try:
            for headers, cap in ((OP, 2), (SUP, SUPERVISOR_CAP)):
                while True:
                    r = http.post("/api/janus/subscribe", json={}, headers=headers)
                    if r.status_code != 201:
                        break
                    taken.append((headers, r.json()["id"]))
                    assert len(taken) <= SUPERVISOR_CAP + 2
                body = r.json()
                assert r.status_code == 409 and body["error"] == "viewer_cap", body
                assert f"{cap}" in body["detail"] and "watch" in body["detail"]
            # someone else's subscription cannot be answered or ended
            other = next(i for h, i in taken if h is SUP)
            assert http.delete(f"/api/janus/subscriptions/{other}", headers=OP).status_code == 409
            bad = {"type": "answer", "sdp": "v=0"}
            r = http.post(f"/api/janus/subscriptions/{other}/answer", json=bad, headers=OP)
            assert r.status_code == 409
        finally:
            for headers, sub_id in taken:
                http.delete(f"/api/janus/subscriptions/{sub_id}", headers=headers)
        assert _video(url)["audience"]["janus"] == {"operator": 0, "supervisor": 0}


def test_operator_stays_direct_and_supervisors_are_routed_through_janus(rig: Any) -> None:
    url, _, _ = rig
    assert _video(url, OP)["route"] == "direct"
    assert _video(url, SUP)["route"] == "janus"

    async def operator_direct() -> int:
        rx = StereoReceiver(url, OPERATOR)
        await rx.start()
        await rx.wait_frames(5, timeout_s=60)
        await rx.close()
        return rx.count(0)

    assert _run(operator_direct()) >= 5


@pytest.mark.browser
def test_supervisor_page_plays_both_eyes_through_janus_and_shows_the_audience(rig: Any) -> None:
    from support.browser import chromium

    url, _, _ = rig
    with chromium() as ctx:
        page = ctx.new_page()
        page.goto(f"{url}/#token={SUPERVISOR}")
        page.wait_for_function(
            "() => [...document.querySelectorAll('#video-area video')]"
            ".filter(v => v.videoWidth > 0 && v.currentTime > 0).length === 2",
            timeout=90_000,
        )
        assert page.eval_on_selector("#video-area", "e => e.dataset.route") == "janus"
        page.wait_for_function(
            "() => +(document.getElementById('video-audience')?.dataset.watching || 0) >= 1",
            timeout=30_000,
        )
        text = page.inner_text("#video-audience")
        assert "watching" in text and "Janus 1" in text
        page.goto("about:blank")  # leaving the page ends its subscription
        _wait(
            lambda: _video(url)["audience"]["janus"]["supervisor"] == 0, 30, "page not counted out"
        )


def test_janus_gone_the_console_says_so_and_serves_direct_peers(rig: Any) -> None:
    url, _, janus = rig
    janus.proc.terminate()
    with contextlib.suppress(Exception):
        janus.proc.wait(timeout=10)
    _wait(lambda: not _video(url)["janus"]["up"], 60, "the console did not notice Janus left")
    seen = _video(url)
    assert seen["route"] == "direct" and seen["audience"]["route"]["supervisor"] == "direct"
    assert "Janus unreachable" in seen["notice"] and "at most 8 supervisors" in seen["notice"]
    r = httpx.post(f"{url}/api/janus/subscribe", json={}, headers=SUP, timeout=10)
    assert r.status_code == 409 and r.json()["error"] == "janus_unavailable"

    async def supervisor_direct() -> int:
        rx = StereoReceiver(url, SUPERVISOR)
        await rx.start()
        await rx.wait_frames(5, timeout_s=60)
        await rx.close()
        return rx.count(1)

    assert _run(supervisor_direct()) >= 5
