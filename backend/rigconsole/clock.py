"""Time sources. Everything that needs time takes a Clock, so tests inject a manual one."""

from __future__ import annotations

import threading
import time
from typing import Protocol


class Clock(Protocol):
    def now(self) -> float:
        """Seconds on this clock (monotonic; simulated seconds for a scaled clock)."""
        ...

    def sleep(self, duration_s: float) -> None:
        """Block for ``duration_s`` seconds of this clock."""
        ...


class MonotonicClock:
    """Real time."""

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, duration_s: float) -> None:
        if duration_s > 0:
            time.sleep(duration_s)


class ScaledClock:
    """Simulated time running ``time_scale`` times faster than real time. The scale can be
    changed while it runs (:meth:`set_scale`): simulated time stays continuous."""

    def __init__(self, time_scale: float) -> None:
        if time_scale <= 0:
            raise ValueError("time_scale must be positive")
        self.time_scale = time_scale
        self._t0 = time.monotonic()
        self._offset_s = 0.0
        self._lock = threading.Lock()

    def now(self) -> float:
        with self._lock:
            return self._offset_s + (time.monotonic() - self._t0) * self.time_scale

    def set_scale(self, time_scale: float) -> None:
        """From now on run ``time_scale`` times faster than real time (no jump in ``now``)."""
        if time_scale <= 0:
            raise ValueError("time_scale must be positive")
        with self._lock:
            real = time.monotonic()
            self._offset_s += (real - self._t0) * self.time_scale
            self._t0, self.time_scale = real, time_scale

    def sleep(self, duration_s: float) -> None:
        if duration_s > 0:
            time.sleep(duration_s / self.time_scale)


class ManualClock:
    """A clock that moves only when told to. ``sleep`` advances it (thread-safe)."""

    def __init__(self, start_s: float = 0.0) -> None:
        self._t = start_s
        self._lock = threading.Lock()

    def now(self) -> float:
        with self._lock:
            return self._t

    def advance(self, duration_s: float) -> None:
        with self._lock:
            self._t += duration_s

    def sleep(self, duration_s: float) -> None:
        if duration_s > 0:
            self.advance(duration_s)
