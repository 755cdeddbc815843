"""One typing.Protocol per device. Real drivers, simulated twins and test fakes satisfy them
structurally. A command returns what was actually sent; ``stop()`` is idempotent and never raises.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


class Transport(Protocol):
    """The byte pipe below a serial driver: a pyserial port or an in-memory/pty pair."""

    def write(self, data: bytes) -> int | None: ...

    def read(self, size: int = 1) -> bytes: ...

    def reset_input_buffer(self) -> None: ...

    def close(self) -> None: ...


class ArmDevice(Protocol):
    """The 5-joint arm with gripper. Setpoints are joint positions in radians."""

    @property
    def initialized(self) -> bool: ...

    @property
    def homed(self) -> bool: ...

    @property
    def busy(self) -> str | None:
        """'initializing' or 'homing' while such a sequence runs, else None."""
        ...

    def initialize(self) -> None:
        """Start the controller (blocks for the device's initialize time)."""
        ...

    def home(self) -> None:
        """Run the homing sequence (blocks for the homing time). Needs initialize()."""
        ...

    def send_setpoint(self, q_rad: F64) -> F64:
        """Command joint positions; returns what was sent (clamped to the joint limits)."""
        ...

    def read_joints(self) -> F64:
        """Measured joint positions (5,) in radians."""
        ...

    def set_gripper(self, opening_m: float) -> float:
        """Command the gripper opening; returns what was sent (clamped)."""
        ...

    def read_gripper(self) -> float: ...

    def stop(self) -> None:
        """Hold the current position. Idempotent, never raises."""
        ...

    def close(self) -> None: ...


class PanTiltDevice(Protocol):
    """The pan/tilt unit. Angles in radians; pan 0/tilt 0 looks along the forearm."""

    def connect(self) -> None:
        """Open the link and configure the unit (terse feedback, limits, speeds)."""
        ...

    def move_to(self, pan_rad: float, tilt_rad: float) -> tuple[float, float]:
        """Command absolute angles; returns the angles actually sent (quantized to positions)."""
        ...

    def read_position(self) -> tuple[float, float]:
        """Current (pan_rad, tilt_rad)."""
        ...

    def set_speed(self, pan_rad_s: float, tilt_rad_s: float) -> tuple[float, float]:
        """Set the desired speeds; returns what was sent."""
        ...

    def limits_rad(self) -> tuple[float, float, float, float]:
        """(pan_min, pan_max, tilt_min, tilt_max) as reported by the unit."""
        ...

    def wait_idle(self, timeout_s: float) -> None:
        """Block until the last position command has completed (the PTU's ``A``)."""
        ...

    def stop(self) -> None:
        """Halt both axes. Idempotent, never raises."""
        ...

    def close(self) -> None: ...


class RangeSensorPair(Protocol):
    """The two IR range sensors on the PTU, read as output voltages."""

    def connect(self) -> None: ...

    def read_voltages(self) -> tuple[float, float]:
        """One reading of each sensor's output voltage, volts."""
        ...

    def stop(self) -> None: ...

    def close(self) -> None: ...


class StereoCamera(Protocol):
    """The two cameras on the PTU head (hardware/cameras.py, sim/cameras.py)."""

    def read(self, width_px: int, height_px: int) -> StereoFrame:
        """The newest left/right pair at this size (BGR uint8 (H, W, 3) each), sharing one
        capture time; a "no signal" pair while a camera is lost. Blocks at most one frame."""
        ...

    def close(self) -> None: ...


class StereoFrame:
    """A left/right image pair that shares one capture time (wall clock, ``time.time()``)."""

    __slots__ = ("left", "right", "signal", "t_capture_s")

    def __init__(
        self, left: NDArray[np.uint8], right: NDArray[np.uint8], t_capture_s: float, signal: bool
    ) -> None:
        self.left = left
        self.right = right
        self.t_capture_s = t_capture_s
        self.signal = signal  # False: a "no signal" placeholder while a camera is lost
