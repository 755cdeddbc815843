"""The transport seam under the Controller-USB driver: one 64-byte OUT, one 64-byte IN.

``PyUsbLink`` opens the real controller with pyusb and its libusb-1.0 backend (VID:PID
09F1:0007, interface 0, the first OUT and the first IN endpoint: SR ``PROTOCOL.md`` §1,
unverified). ``sim/er4u_link.py`` is the same seam over the byte-level emulator.
"""

from __future__ import annotations

from typing import Any, Protocol


class LinkTimeout(OSError):
    """The controller did not answer within the timeout."""


class LinkLost(OSError):
    """The controller is gone (unplugged, powered off, the device cannot be opened)."""


class UsbLink(Protocol):
    def write(self, data: bytes, timeout_ms: int) -> int: ...

    def read(self, size: int, timeout_ms: int) -> bytes: ...

    def close(self) -> None: ...


class PyUsbLink:
    """The real controller through pyusb (imported here only: the emulated rig needs none)."""

    def __init__(self, vid: int, pid: int) -> None:
        try:
            import usb.core
            import usb.util
        except ImportError as exc:  # pragma: no cover - pyusb is a declared dependency
            raise LinkLost(f"pyusb is not installed: {exc}") from exc
        self._usb_core: Any = usb.core
        dev: Any = usb.core.find(idVendor=vid, idProduct=pid)
        if dev is None:
            raise LinkLost(f"no USB device {vid:04X}:{pid:04X}")
        try:
            dev.set_configuration()
            intf = dev.get_active_configuration()[(0, 0)]
            direction = usb.util.endpoint_direction
            self._out: Any = usb.util.find_descriptor(
                intf, custom_match=lambda e: direction(e.bEndpointAddress) == usb.util.ENDPOINT_OUT
            )
            self._in: Any = usb.util.find_descriptor(
                intf, custom_match=lambda e: direction(e.bEndpointAddress) == usb.util.ENDPOINT_IN
            )
        except usb.core.USBError as exc:
            raise LinkLost(f"cannot open {vid:04X}:{pid:04X}: {exc}") from exc
        if self._out is None or self._in is None:
            raise LinkLost("the controller has no IN/OUT endpoint pair on interface 0")
        self._dev = dev

    def _translate(self, exc: Exception) -> OSError:
        if isinstance(exc, self._usb_core.USBTimeoutError):
            return LinkTimeout(str(exc))
        return LinkLost(str(exc))

    def write(self, data: bytes, timeout_ms: int) -> int:
        try:
            return int(self._out.write(data, timeout=timeout_ms))
        except self._usb_core.USBError as exc:
            raise self._translate(exc) from exc

    def read(self, size: int, timeout_ms: int) -> bytes:
        try:
            return bytes(self._in.read(size, timeout=timeout_ms))
        except self._usb_core.USBError as exc:
            raise self._translate(exc) from exc

    def close(self) -> None:
        try:
            import usb.util

            usb.util.dispose_resources(self._dev)
        except Exception:  # closing never raises
            pass


def enumerate_controllers(vid: int, pid: int) -> list[str]:
    """Bus/address of every matching device, without opening any (check-arm step 1)."""
    try:
        import usb.core
    except ImportError:
        return []
    found: Any = usb.core.find(find_all=True, idVendor=vid, idProduct=pid) or []
    return [f"bus {d.bus} address {d.address}" for d in found]
