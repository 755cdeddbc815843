"""The PTU and the range sensors as the web process sees them: the device Protocols
(hardware/protocols.py) answered by the core, so a scan's patterns (mapping/patterns.py) run
unchanged while the serial ports stay in the core. Each PTU move carries its source, and the
core's arbiter decides whether that source may move the PTU now.
"""

from __future__ import annotations

from rigconsole.core.client import CoreClient


class CorePtu:
    """Satisfies :class:`rigconsole.hardware.protocols.PanTiltDevice` through the core."""

    def __init__(self, core: CoreClient, source: str) -> None:
        self.core = core
        self.source = source

    def connect(self) -> None:
        """The core connects and reconnects the PTU itself."""

    def move_to(self, pan_rad: float, tilt_rad: float) -> tuple[float, float]:
        pan, tilt = self.core.call("ptu_move", pan_rad=pan_rad, tilt_rad=tilt_rad,
                                   source=self.source)  # fmt: skip
        return float(pan), float(tilt)

    def read_position(self) -> tuple[float, float]:
        pan, tilt = self.core.call("ptu_read")
        return float(pan), float(tilt)

    def set_speed(self, pan_rad_s: float, tilt_rad_s: float) -> tuple[float, float]:
        pan, tilt = self.core.call("ptu_set_speed", pan_rad_s=pan_rad_s, tilt_rad_s=tilt_rad_s)
        return float(pan), float(tilt)

    def limits_rad(self) -> tuple[float, float, float, float]:
        return self.core.state().ptu_limits_rad

    def wait_idle(self, timeout_s: float) -> None:
        self.core.call("ptu_wait_idle", reply_timeout_s=timeout_s + 5.0, timeout_s=timeout_s)

    def stop(self) -> None:
        try:
            self.core.call("ptu_stop")
        except Exception:  # stop never raises (the core may be down: then nothing moves)
            return

    def close(self) -> None:
        """The core owns the port."""


class CoreRanges:
    """Satisfies :class:`rigconsole.hardware.protocols.RangeSensorPair` through the core."""

    def __init__(self, core: CoreClient) -> None:
        self.core = core

    def connect(self) -> None:
        """The core connects and reconnects the sensors itself."""

    def read_voltages(self) -> tuple[float, float]:
        a, b = self.core.call("ranges_read")
        return float(a), float(b)

    def stop(self) -> None:
        """Nothing to stop: the sensors only answer reads."""

    def close(self) -> None:
        """The core owns the port."""
