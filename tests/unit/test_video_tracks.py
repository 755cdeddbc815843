"""A viewer's track joins at a keyframe, and a viewer that falls behind skips to the next
keyframe instead of slowing the others or showing a corrupted picture."""

from __future__ import annotations

import asyncio

from rigconsole.video.tracks import EyeTrack


def _track(loop: asyncio.AbstractEventLoop, queue_frames: int = 3) -> tuple[EyeTrack, list[int]]:
    track = EyeTrack(0, loop, queue_frames)
    asks: list[int] = []
    track.on_backlog = lambda: asks.append(1)
    return track, asks


def test_track_starts_at_a_keyframe() -> None:
    async def run() -> list[str]:
        track, _ = _track(asyncio.get_running_loop())
        track.push("p1", keyframe=False, packets=True)
        track.push("k2", keyframe=True, packets=True)
        track.push("p3", keyframe=False, packets=True)
        return [await track.recv(), await track.recv()]

    assert asyncio.run(run()) == ["k2", "p3"]


def test_slow_viewer_drops_its_backlog_and_waits_for_the_next_keyframe() -> None:
    async def run() -> tuple[list[str], int, int]:
        track, asks = _track(asyncio.get_running_loop(), queue_frames=3)
        for item, key in [("k0", True), ("p1", False), ("p2", False), ("p3", False)]:
            track.push(item, keyframe=key, packets=True)  # p3 overflows the queue of 3
        track.push("p4", keyframe=False, packets=True)  # still waiting for a keyframe
        track.push("k5", keyframe=True, packets=True)
        track.push("p6", keyframe=False, packets=True)
        return [await track.recv(), await track.recv()], len(asks), track.dropped

    got, asks, dropped = asyncio.run(run())
    assert got == ["k5", "p6"]
    assert asks == 1  # the shared encoders were asked for a keyframe once
    assert dropped == 5  # k0 p1 p2 cleared, p3 and p4 skipped


def test_stopped_track_ends_a_waiting_receiver() -> None:
    async def run() -> bool:
        from aiortc.mediastreams import MediaStreamError

        track, _ = _track(asyncio.get_running_loop())
        waiter = asyncio.ensure_future(track.recv())
        await asyncio.sleep(0)
        track.stop()
        try:
            await waiter
        except MediaStreamError:
            return True
        return False

    assert asyncio.run(run())
