"""The PTU and the range sensors inside the core: one lock per serial device, a poller that
keeps their newest readings, faults, timeouts and reconnects, and the calls the web process
makes through the core (moves, reads). The web process never touches a serial port.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable
from typing import Any

from rigconsole.config import ConsoleConfig
from rigconsole.core.registry import Devices
from rigconsole.core.state import DeviceState
from rigconsole.errors import BadRequest
from rigconsole.hardware.errors import DeviceError, DeviceTimeout

POLL_PERIOD_S = 0.1
# at rest (nothing moving, nothing commanded for ACTIVE_HOLD_S) the readings only feed the
# display: they are polled at this period instead (a serial round trip each, on the real rig
# too); any motion, a PTU command or a changed PTU reading returns to POLL_PERIOD_S at once
IDLE_POLL_PERIOD_S = 0.5
ACTIVE_HOLD_S = 3.0
RECONNECT_PERIOD_S = 2.0

DeviceEvent = Callable[[str, str, dict[str, Any]], None]


class _Reading:
    def __init__(self, name: str) -> None:
        self.name = name
        self.value: tuple[float, float] = (0.0, 0.0)
        self.t_s = 0.0
        self.fault: str | None = None
        self.timeouts = 0
        self.lock = threading.Lock()  # one caller on the serial line at a time

    def state(self) -> DeviceState:
        return DeviceState(self.value, self.t_s, self.fault, self.timeouts)


class PolledDevices:
    def __init__(
        self,
        cfg: ConsoleConfig,
        devices: Devices,
        on_event: DeviceEvent,
        busy: Callable[[], bool] = lambda: True,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.devices = devices
        self.on_event = on_event
        self.busy = busy  # the core: the arm moving, homing, a scan or a plan
        self.clock = clock
        self._active_until = -float("inf")
        self._last_read_s = -float("inf")
        self.ptu_limits_rad = (-2.77, 2.77, -0.81, 0.52)
        self._ptu = _Reading("ptu")
        self._range = _Reading("range")
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._poll, name="device-poller", daemon=True)

    # ---- lifecycle -----------------------------------------------------------------------
    def start(self) -> None:
        self._connect_ptu()
        self._connect_ranges()
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self.devices.ptu.stop()

    # ---- state ---------------------------------------------------------------------------
    @property
    def ptu_fault(self) -> str | None:
        return self._ptu.fault

    def ptu_state(self) -> DeviceState:
        return self._ptu.state()

    def range_state(self) -> DeviceState:
        return self._range.state()

    # ---- faults --------------------------------------------------------------------------
    def _fault(self, reading: _Reading, exc: DeviceError) -> None:
        if isinstance(exc, DeviceTimeout):
            reading.timeouts += 1
        if reading.fault is None:
            self.on_event("device_fault", str(exc), {"device": reading.name})
        reading.fault = str(exc)

    def power_cycled(self, device: str) -> None:
        """Simulation reset: the device was switched off and on behind its driver's back.
        Recorded as its fault, so the poller reconnects (re-initialises) it at its next retry."""
        reading = self._ptu if device == "ptu" else self._range
        self._fault(reading, DeviceError(device, "power cycled (simulation reset)"))

    def _recovered(self, reading: _Reading, text: str) -> None:
        if reading.fault:
            self.on_event("device_recovered", text, {"device": reading.name})
        reading.fault = None

    def _call(self, reading: _Reading, fn: Callable[[], Any]) -> Any:
        """One driver call under the device's lock; a fault is recorded, then re-raised."""
        if reading.fault:
            raise DeviceError(reading.name, reading.fault)
        with reading.lock:
            try:
                return fn()
            except DeviceError as exc:
                self._fault(reading, exc)
                raise

    def _connect_ptu(self) -> bool:
        try:
            with self._ptu.lock:
                self.devices.ptu.connect()
                self.ptu_limits_rad = self.devices.ptu.limits_rad()
            self._recovered(self._ptu, "PTU reconnected")
            return True
        except DeviceError as exc:
            self._fault(self._ptu, exc)
            return False

    def _connect_ranges(self) -> bool:
        try:
            with self._range.lock:
                self.devices.ranges.connect()
            self._recovered(self._range, "range sensors reconnected")
            return True
        except DeviceError as exc:
            self._fault(self._range, exc)
            return False

    # ---- the poller ----------------------------------------------------------------------
    def read_due(self) -> bool:
        """Whether the poller reads the devices now: every period while anything moves or
        was commanded lately, every ``IDLE_POLL_PERIOD_S`` at rest."""
        now = self.clock()
        if self.busy() or now < self._active_until:
            return True
        return now - self._last_read_s >= IDLE_POLL_PERIOD_S - 1e-9

    def _poll(self) -> None:
        last_retry = 0.0
        while not self._stop.wait(POLL_PERIOD_S):
            now = time.monotonic()
            retry = now - last_retry > RECONNECT_PERIOD_S
            if not (self.read_due() or retry):
                continue
            self._last_read_s = self.clock()
            if not self._ptu.fault or (retry and self._connect_ptu()):
                with contextlib.suppress(DeviceError):  # recorded as the PTU's fault
                    self.ptu_read()
            if not self._range.fault or (retry and self._connect_ranges()):
                with contextlib.suppress(DeviceError):
                    self.ranges_read()
            if retry:
                last_retry = now

    # ---- calls ---------------------------------------------------------------------------
    def ptu_read(self) -> tuple[float, float]:
        pos: tuple[float, float] = self._call(self._ptu, self.devices.ptu.read_position)
        if pos != self._ptu.value:  # still moving: keep reading at the full rate
            self._active_until = self.clock() + ACTIVE_HOLD_S
        self._ptu.value, self._ptu.t_s = pos, time.monotonic()
        return pos

    def ptu_move(self, pan_rad: float, tilt_rad: float) -> tuple[float, float]:
        pmin, pmax, tmin, tmax = self.ptu_limits_rad
        if not (pmin <= pan_rad <= pmax and tmin <= tilt_rad <= tmax):
            field = "pan_rad" if not pmin <= pan_rad <= pmax else "tilt_rad"
            lo, hi = (pmin, pmax) if field == "pan_rad" else (tmin, tmax)
            raise BadRequest(f"{field} must be within [{lo:.3f}, {hi:.3f}]", field=field)
        self._active_until = self.clock() + ACTIVE_HOLD_S
        sent: tuple[float, float] = self._call(
            self._ptu, lambda: self.devices.ptu.move_to(pan_rad, tilt_rad)
        )
        return sent

    def ptu_set_speed(self, pan_rad_s: float, tilt_rad_s: float) -> tuple[float, float]:
        self._active_until = self.clock() + ACTIVE_HOLD_S
        sent: tuple[float, float] = self._call(
            self._ptu, lambda: self.devices.ptu.set_speed(pan_rad_s, tilt_rad_s)
        )
        return sent

    def ptu_wait_idle(self, timeout_s: float) -> None:
        self._call(self._ptu, lambda: self.devices.ptu.wait_idle(timeout_s))

    def ptu_stop(self) -> None:
        with self._ptu.lock:
            self.devices.ptu.stop()

    def ranges_read(self) -> tuple[float, float]:
        volts: tuple[float, float] = self._call(self._range, self.devices.ranges.read_voltages)
        self._range.value, self._range.t_s = volts, time.monotonic()
        return volts
