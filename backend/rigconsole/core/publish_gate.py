"""When the core publishes its state: every tick while anything in it changes, and at rest
(when only the tick counter and the clock would change) every ``rest_period_s``.

An idle console then costs a few microseconds per tick for the state instead of building and
pickling it 100 times a second; nothing a reader can see is delayed, because any change —
a motion, a reading, a request handled, an event — publishes on that tick.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Hashable


class PublishGate:
    def __init__(self, rest_period_s: float, clock: Callable[[], float] = time.monotonic) -> None:
        self.rest_period_s = rest_period_s
        self._clock = clock
        self._last: Hashable = None
        self._t_s = -float("inf")
        self.skipped = 0

    def due(self, signature: Hashable) -> bool:
        """True if a state with this ``signature`` (everything but the tick and the time)
        must be published now; remembers it as published."""
        now = self._clock()
        if signature == self._last and now - self._t_s < self.rest_period_s:
            self.skipped += 1
            return False
        self._last, self._t_s = signature, now
        return True
