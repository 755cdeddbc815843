"""The state streams' fan-out: each state is built and encoded once per frame, however many
clients listen, and connections past the configured cap are refused."""

from __future__ import annotations

import asyncio
import json

import pytest

from rigconsole.api.state_hub import StateHub, TooManyClients


def test_every_client_gets_the_same_frame_built_and_encoded_once() -> None:
    builds = 0

    def build() -> str:
        nonlocal builds
        builds += 1
        return json.dumps({"frame": builds})

    async def main() -> list[list[str]]:
        hub = StateHub(build, rate_hz=200.0)

        async def client() -> list[str]:
            frame, texts = 0, []
            for _ in range(8):
                frame, text = await hub.next_frame(frame)
                texts.append(text)
            return texts

        out = await asyncio.gather(*(client() for _ in range(50)))
        await hub.close()
        return out

    streams = asyncio.run(main())
    frames = {text for stream in streams for text in stream}
    # 50 clients x 8 frames: a handful of builds (one per frame), not 400
    assert builds <= 20
    assert len(frames) <= builds
    for stream in streams:  # every client saw frames in order, none twice
        numbers = [json.loads(t)["frame"] for t in stream]
        assert numbers == sorted(set(numbers))


def test_connections_past_the_cap_are_refused_and_leaving_frees_a_place() -> None:
    hub = StateHub(lambda: "{}", rate_hz=30.0)
    hub.admit("state", 2)
    hub.admit("state", 2)
    with pytest.raises(TooManyClients):
        hub.admit("state", 2)
    assert hub.refused == {"state": 1}
    hub.admit("teleop", 1)  # counted per kind
    hub.leave("state")
    hub.admit("state", 2)
    assert hub.counts == {"state": 2, "teleop": 1}


def test_a_client_arriving_after_a_pause_gets_a_fresh_frame_not_the_last_one() -> None:
    builds = 0

    def build() -> str:
        nonlocal builds
        builds += 1
        return json.dumps({"frame": builds})

    async def main() -> tuple[str, str]:
        hub = StateHub(build, rate_hz=200.0)
        first = (await hub.next_frame(0))[1]
        await asyncio.sleep(0.2)  # nobody listens: the producer stops after a few frames
        assert not hub.running
        later = (await hub.next_frame(0))[1]
        await hub.close()
        return first, later

    first, later = asyncio.run(main())
    assert json.loads(later)["frame"] > json.loads(first)["frame"] + 1
