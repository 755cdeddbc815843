"""Thread priorities: background work (video encoding, camera rendering) runs nicer than the
servo loop, so that under a full CPU the scheduler keeps the loop on time and lets frames slip.
On Linux nice is per thread and inherited by the threads a library starts (x264's)."""

from __future__ import annotations

import contextlib
import os
import threading

BACKGROUND_NICE = 5


def lower_priority(nice: int = BACKGROUND_NICE) -> None:
    """Make the calling thread ``nice`` steps nicer (never raises; a no-op where unsupported)."""
    with contextlib.suppress(OSError, AttributeError):
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), nice)
