"""Typed device errors. The API maps DeviceError to 503."""

from __future__ import annotations


class DeviceError(RuntimeError):
    """A device failed or did not answer; the rig stays safe."""

    def __init__(self, device: str, message: str) -> None:
        super().__init__(f"{device}: {message}")
        self.device = device


class DeviceTimeout(DeviceError):
    """No reply within the configured timeout."""


class DeviceRefused(DeviceError):
    """The device answered with an error (e.g. a PTU ``!`` reply)."""


class NotReady(DeviceError):
    """The device is not initialized or not homed for this command."""


class ArmFault(DeviceError):
    """A latched arm controller fault: ``fault`` is one of ``emergency``, ``impact``,
    ``position_error``, ``usb_timeout``, ``usb_disconnected``, ``protocol``, ``homing_timeout``,
    ``homing_stopped``.
    The arm is stopped; only a new initialize clears it."""

    def __init__(self, fault: str, message: str) -> None:
        super().__init__("arm", f"{fault}: {message}")
        self.fault = fault
