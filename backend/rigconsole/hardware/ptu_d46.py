"""Serial driver for the Directed Perception PTU-D46 pan/tilt unit (ASCII protocol, HARDWARE.md 2).

Angles in radians: pan 0 / tilt 0 looks along the forearm, positive pan = left, positive tilt =
up, which is the unit's own sign convention (``PP2600`` is far left, ``TX`` is up), so a
position converts to radians by the reported resolution alone.

Every command is one request/reply exchange under one lock: the command goes out with a space
delimiter, the driver reads lines until one starts with ``*`` (done) or ``!`` (refused, raised as
:class:`PtuRefused`). Echoed command text, banners and the asynchronous ``!P``/``!T`` limit
notices are recognised and never taken for a reply; notices are kept in :attr:`limit_hits`.
Nothing is clamped: an angle outside the limits the unit reported raises :class:`PtuRangeError`
before anything is sent.
"""

from __future__ import annotations

import logging
import math
import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import serial

from rigconsole.clock import Clock, MonotonicClock
from rigconsole.hardware.errors import DeviceError, DeviceRefused, DeviceTimeout, NotReady

log = logging.getLogger(__name__)

DEVICE = "ptu"
# the unit's init: terse feedback, no echo, independent (position) control, immediate execution,
# soft limits on; then the geometry is read back rather than assumed
INIT_COMMANDS = ("FT", "ED", "CI", "I", "LE")
_ARCSEC_PER_RAD = 180.0 * 3600.0 / math.pi
# pyserial read timeout: the slice after which a waiting read re-checks its deadline
_READ_SLICE_S = 0.02
_NOTICES = re.compile(r"^(?:![PT](?![a-z]))+")
_NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?")


def ptu_positions_to_rad(positions: float, resolution_arcsec: float) -> float:
    """Unit positions to radians; ``resolution_arcsec`` is what ``PR``/``TR`` reported."""
    return positions * resolution_arcsec / _ARCSEC_PER_RAD


def rad_to_positions(angle_rad: float, resolution_arcsec: float) -> int:
    """Radians to the nearest whole unit position (the quantization the unit applies)."""
    return round(angle_rad * _ARCSEC_PER_RAD / resolution_arcsec)


class PtuRangeError(ValueError):
    """A requested angle or speed is outside what the unit accepts; nothing was sent."""


class PtuRefused(DeviceRefused):
    """The unit answered ``!``: ``reply`` is its text (``Maximum allowable Pan position ...``)."""

    def __init__(self, command: str, reply: str) -> None:
        super().__init__(DEVICE, f"{command!r} refused: {reply}")
        self.command = command
        self.reply = reply


class SerialPort(Protocol):
    """What the driver needs from a pyserial ``Serial``."""

    @property
    def in_waiting(self) -> int: ...

    def write(self, data: bytes) -> int | None: ...

    def read(self, size: int = 1) -> bytes: ...

    def reset_input_buffer(self) -> None: ...

    def close(self) -> None: ...


SerialFactory = Callable[..., SerialPort]


@dataclass(frozen=True)
class PtuGeometry:
    """What the unit reported at connect: resolutions (arc-s/position) and limits (positions)."""

    pan_resolution_arcsec: float
    tilt_resolution_arcsec: float
    pan_min: int
    pan_max: int
    tilt_min: int
    tilt_max: int

    def to_rad(self, pan: float, tilt: float) -> tuple[float, float]:
        return (
            ptu_positions_to_rad(pan, self.pan_resolution_arcsec),
            ptu_positions_to_rad(tilt, self.tilt_resolution_arcsec),
        )

    def limits_rad(self) -> tuple[float, float, float, float]:
        pan_min, tilt_min = self.to_rad(self.pan_min, self.tilt_min)
        pan_max, tilt_max = self.to_rad(self.pan_max, self.tilt_max)
        return pan_min, pan_max, tilt_min, tilt_max

    def positions(self, pan_rad: float, tilt_rad: float) -> tuple[int, int]:
        """Quantized targets; PtuRangeError if an angle is outside the reported limits."""
        pan_min, pan_max, tilt_min, tilt_max = self.limits_rad()
        for name, value, lo, hi in (
            ("pan_rad", pan_rad, pan_min, pan_max),
            ("tilt_rad", tilt_rad, tilt_min, tilt_max),
        ):
            if not (math.isfinite(value) and lo - 1e-12 <= value <= hi + 1e-12):
                raise PtuRangeError(f"{name}={value} is outside the unit's [{lo:.4f}, {hi:.4f}]")
        return (
            rad_to_positions(pan_rad, self.pan_resolution_arcsec),
            rad_to_positions(tilt_rad, self.tilt_resolution_arcsec),
        )


class PtuD46:
    """The PTU-D46 on ``port``. Satisfies :class:`~rigconsole.hardware.protocols.PanTiltDevice`.

    ``timeout_s`` bounds each reply (real time: it is a property of the serial link);
    ``wait_idle`` deadlines and its polling run on ``clock``.
    """

    def __init__(
        self,
        port: str,
        *,
        baud: int = 9600,
        timeout_s: float = 0.5,
        clock: Clock | None = None,
        serial_factory: SerialFactory | None = None,
        poll_interval_s: float = 0.05,
    ) -> None:
        self.port = port
        self.baud = baud
        self.timeout_s = timeout_s
        self.poll_interval_s = poll_interval_s
        self._clock: Clock = clock or MonotonicClock()
        self._factory: SerialFactory = serial_factory or serial.Serial
        self._lock = threading.RLock()
        self._serial: SerialPort | None = None
        self._rx = bytearray()
        self._geometry: PtuGeometry | None = None
        self._target: tuple[int, int] | None = None
        self.limit_hits: list[tuple[float, str]] = []
        """(clock time, ``"P"`` or ``"T"``) for every asynchronous limit notice seen."""

    # ---- lifecycle ----------------------------------------------------------------------------

    @property
    def connected(self) -> bool:
        return self._serial is not None and self._geometry is not None

    @property
    def geometry(self) -> PtuGeometry:
        if self._geometry is None:
            raise NotReady(DEVICE, "not connected")
        return self._geometry

    def connect(self) -> None:
        """Open the port (8N1, no flow control), initialise the unit, read its geometry.

        Calling it again reopens the link (the same as :meth:`reconnect`).
        """
        with self._lock:
            self.close()
            try:
                self._serial = self._factory(
                    self.port,
                    baudrate=self.baud,
                    bytesize=serial.EIGHTBITS,
                    parity=serial.PARITY_NONE,
                    stopbits=serial.STOPBITS_ONE,
                    timeout=_READ_SLICE_S,
                    write_timeout=self.timeout_s,
                    xonxoff=False,
                    rtscts=False,
                    dsrdtr=False,
                )
                self._serial.reset_input_buffer()
            except (OSError, ValueError) as exc:
                self._serial = None
                raise DeviceError(DEVICE, f"cannot open {self.port}: {exc}") from exc
            self._initialize()

    def _initialize(self) -> None:
        for command in INIT_COMMANDS:
            self._request(command)
        self._geometry = PtuGeometry(
            pan_resolution_arcsec=self._query_number("PR"),
            tilt_resolution_arcsec=self._query_number("TR"),
            pan_min=round(self._query_number("PN")),
            pan_max=round(self._query_number("PX")),
            tilt_min=round(self._query_number("TN")),
            tilt_max=round(self._query_number("TX")),
        )
        # notices printed while the unit calibrated at power-up are not faults of this session
        self.limit_hits.clear()
        self._target = None
        log.info("PTU on %s: %s", self.port, self._geometry)

    def reconnect(self) -> None:
        """Recover after a fault: close, reopen, re-initialise."""
        self.connect()

    def close(self) -> None:
        """Close the port. Idempotent, never raises."""
        with self._lock:
            port, self._serial, self._geometry = self._serial, None, None
            self._rx.clear()
            if port is not None:
                try:
                    port.close()
                except Exception as exc:
                    log.debug("closing %s: %s", self.port, exc)

    # ---- PanTiltDevice ------------------------------------------------------------------------

    def move_to(self, pan_rad: float, tilt_rad: float) -> tuple[float, float]:
        """Command absolute angles; returns the angles sent (quantized to whole positions).

        Raises PtuRangeError (a ValueError) before sending if an angle is outside the limits.
        """
        with self._lock:
            geometry = self.geometry
            pan, tilt = geometry.positions(pan_rad, tilt_rad)
            self._target = None  # if only pan is accepted, wait_idle falls back to the unit's A
            self._request(f"PP{pan}")
            self._request(f"TP{tilt}")
            self._target = (pan, tilt)
            return geometry.to_rad(pan, tilt)

    def read_position(self) -> tuple[float, float]:
        with self._lock:
            return self.geometry.to_rad(*self._read_positions())

    def set_speed(self, pan_rad_s: float, tilt_rad_s: float) -> tuple[float, float]:
        """Desired speeds (magnitudes), quantized to positions/s; the unit checks its bounds."""
        for name, value in (("pan_rad_s", pan_rad_s), ("tilt_rad_s", tilt_rad_s)):
            if not (math.isfinite(value) and value >= 0):
                raise PtuRangeError(f"{name}={value} must be a finite speed magnitude")
        with self._lock:
            geometry = self.geometry
            pan = rad_to_positions(pan_rad_s, geometry.pan_resolution_arcsec)
            tilt = rad_to_positions(tilt_rad_s, geometry.tilt_resolution_arcsec)
            self._request(f"PS{pan}")
            self._request(f"TS{tilt}")
            return geometry.to_rad(pan, tilt)

    def limits_rad(self) -> tuple[float, float, float, float]:
        """(pan_min, pan_max, tilt_min, tilt_max) from the unit's PN/PX/TN/TX and PR/TR."""
        return self.geometry.limits_rad()

    def wait_idle(self, timeout_s: float) -> None:
        """Block until the last move has completed, at most ``timeout_s`` on the clock.

        Polls the positions (releasing the lock between polls, so :meth:`stop` is never held
        up), then confirms with the unit's ``A``. DeviceTimeout if the move does not finish.
        """
        start_s = self._clock.now()
        while not self._at_target():
            if self._clock.now() - start_s >= timeout_s:
                raise DeviceTimeout(DEVICE, f"move not finished within {timeout_s} s")
            self._clock.sleep(self.poll_interval_s)
        with self._lock:
            self._request("A")  # at the target already: the unit confirms at once
            self._target = None

    def stop(self) -> None:
        """Halt both axes. Idempotent, never raises (also with the port closed or dead)."""
        self._target = None
        if self._serial is None:
            return
        if not self._lock.acquire(timeout=self.timeout_s):
            try:  # a request holds the link: halt anyway, its reply is drained later
                self._serial.write(b"H ")
            except Exception as exc:
                log.warning("PTU halt write: %s", exc)
            return
        try:
            self._request("H")
        except Exception as exc:
            log.warning("PTU halt: %s", exc)
        finally:
            self._lock.release()

    # ---- raw access ---------------------------------------------------------------------------

    def command(self, command: str, *, timeout_s: float | None = None) -> str:
        """Send one raw command (no delimiter); return the reply text after ``*``.

        For diagnostics and tests: raises PtuRefused / DeviceTimeout like any request.
        """
        with self._lock:
            return self._request(command, timeout_s=timeout_s)

    # ---- request / reply ----------------------------------------------------------------------

    def _at_target(self) -> bool:
        target = self._target
        if target is None:
            return True
        with self._lock:
            return self._read_positions() == target

    def _read_positions(self) -> tuple[int, int]:
        return round(self._query_number("PP")), round(self._query_number("TP"))

    def _query_number(self, command: str) -> float:
        reply = self._request(command)
        match = _NUMBER.search(reply)
        if match is None:
            raise DeviceError(DEVICE, f"unexpected reply {reply!r} to {command!r}")
        return float(match.group())

    def _request(self, command: str, *, timeout_s: float | None = None) -> str:
        """One exchange; the reply text after ``*``. Caller holds the lock."""
        port = self._require_port()
        self._drain(port)
        try:
            port.write(f"{command} ".encode("ascii"))
        except (OSError, serial.SerialTimeoutException) as exc:
            raise DeviceError(DEVICE, f"write failed: {exc}") from exc
        wait_s = self.timeout_s if timeout_s is None else timeout_s
        deadline_s = time.monotonic() + wait_s
        while True:
            line = self._read_line(port, deadline_s)
            if line is None:
                raise DeviceTimeout(DEVICE, f"no reply to {command!r} within {wait_s:g} s")
            reply = self._classify(line, command)
            if reply is None:
                continue
            if reply.startswith("!"):
                raise PtuRefused(command, reply[1:].strip())
            return reply[1:].strip()

    def _require_port(self) -> SerialPort:
        if self._serial is None:
            raise NotReady(DEVICE, "not connected")
        return self._serial

    def _read_line(self, port: SerialPort, deadline_s: float) -> bytes | None:
        while True:
            ends = [i for i in (self._rx.find(b"\r"), self._rx.find(b"\n")) if i >= 0]
            if ends:
                end = min(ends)
                line = bytes(self._rx[:end])
                del self._rx[: end + 1]
                if line.strip():
                    return line
                continue
            if time.monotonic() >= deadline_s:
                return None
            try:
                self._rx += port.read(max(1, port.in_waiting))
            except OSError as exc:
                raise DeviceError(DEVICE, f"read failed: {exc}") from exc

    def _classify(self, line: bytes, command: str) -> str | None:
        """The reply in ``line`` (``*...``/``!...``), or None for echo, banners, notices."""
        try:
            text = line.decode("ascii")
        except UnicodeDecodeError:
            text = ""
        if not text or not text.isprintable():
            raise DeviceError(DEVICE, f"unintelligible reply {line[:32]!r} to {command!r}")
        text = text.strip()
        if text.upper().startswith(command.upper()):
            text = text[len(command) :].strip()  # the unit echoed the command
        text = self._strip_notices(text)
        if text.startswith(("*", "!")):
            return text
        log.debug("PTU: ignoring %r", text)
        return None

    def _strip_notices(self, text: str) -> str:
        match = _NOTICES.match(text)
        if match is None:
            return text
        level = logging.INFO if self._geometry is None else logging.WARNING
        for axis in match.group()[1::2]:
            log.log(level, "PTU: limit notice !%s", axis)
            self.limit_hits.append((self._clock.now(), axis))
        return text[match.end() :].strip()

    def _drain(self, port: SerialPort) -> None:
        """Drop stale input (late replies) before a request; keep the limit notices in it."""
        try:
            waiting = port.in_waiting
            stale = bytes(self._rx) + (port.read(waiting) if waiting else b"")
        except OSError as exc:
            raise DeviceError(DEVICE, f"read failed: {exc}") from exc
        self._rx.clear()
        for raw in stale.replace(b"\r", b"\n").split(b"\n"):
            text = raw.decode("ascii", errors="replace").strip()
            if text:
                log.debug("PTU: stale input %r", self._strip_notices(text))


if TYPE_CHECKING:
    from rigconsole.hardware.protocols import PanTiltDevice

    def _satisfies_protocol(ptu: PtuD46) -> PanTiltDevice:
        return ptu
