"""One state, encoded once, for every client: the state streams' fan-out.

A single task builds the rig's state at ``rate_hz`` while anyone listens (in a worker thread:
the JSON-able dict comes from the core's shared-memory snapshot plus the web side's services),
encodes it to JSON once, and wakes every subscriber; /ws/state sends those bytes as they are,
/ws/teleop splices them into its per-connection message. So N clients cost N sends, not N
state builds and N encodings. Connection counts per kind are capped here too.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable

log = logging.getLogger(__name__)


class TooManyClients(Exception):
    pass


class StateHub:
    def __init__(self, build: Callable[[], str], rate_hz: float) -> None:
        """``build`` returns one state frame as JSON text (the console: the RigState model's
        JSON, api/state_schema.py)."""
        self._build = build
        self.period_s = 1.0 / rate_hz
        self._frame: tuple[int, str] = (0, "null")
        self._changed = asyncio.Condition()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._listeners = 0
        self._task: asyncio.Task[None] | None = None
        self.counts: dict[str, int] = {}
        self.refused: dict[str, int] = {}

    # ---- connection limits ---------------------------------------------------------------
    def admit(self, kind: str, limit: int) -> None:
        """Count a new connection of ``kind``; raise TooManyClients past ``limit``."""
        if self.counts.get(kind, 0) >= limit:
            self.refused[kind] = self.refused.get(kind, 0) + 1
            raise TooManyClients(f"at most {limit} {kind} connections")
        self.counts[kind] = self.counts.get(kind, 0) + 1

    def leave(self, kind: str) -> None:
        self.counts[kind] = max(0, self.counts.get(kind, 0) - 1)

    # ---- frames --------------------------------------------------------------------------
    async def next_frame(self, after: int) -> tuple[int, str]:
        """The first frame newer than ``after`` (its number and its JSON text)."""
        self._bind(asyncio.get_running_loop())
        self._listeners += 1
        try:
            if self._ensure_running():  # the last frame is from before a pause: a fresh one
                after = max(after, self._frame[0])
            async with self._changed:
                await self._changed.wait_for(lambda: self._frame[0] > after)
                return self._frame
        finally:
            self._listeners -= 1

    def _bind(self, loop: asyncio.AbstractEventLoop) -> None:
        """One producer per event loop (uvicorn has one; a test client may start several)."""
        if loop is not self._loop:
            self._loop = loop
            self._changed = asyncio.Condition()
            self._task = None

    @property
    def running(self) -> bool:
        """The producer is building frames (it stops when nobody listens)."""
        return self._task is not None and not self._task.done()

    def _ensure_running(self) -> bool:
        """Start the producer if it is not running; True if it was started now."""
        if not self.running:
            self._task = asyncio.get_running_loop().create_task(self._run())
            return True
        return False

    async def _run(self) -> None:
        loop = asyncio.get_running_loop()
        next_t = loop.time()
        idle_frames = 0
        while idle_frames < 10:  # stop when nobody has listened for a while
            try:
                text = await asyncio.to_thread(self._build)
            except Exception:  # one bad frame must not end the stream
                log.exception("state frame skipped")
                text = ""
            if text:
                async with self._changed:
                    self._frame = (self._frame[0] + 1, text)
                    self._changed.notify_all()
            idle_frames = idle_frames + 1 if self._listeners == 0 else 0
            next_t += self.period_s
            delay = next_t - loop.time()
            if delay < -self.period_s:
                next_t = loop.time()
            await asyncio.sleep(max(0.0, delay))

    async def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
