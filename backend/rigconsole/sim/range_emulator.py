"""Byte-level emulator of a ByVac BV4221 USB-I2C bridge with a PCF8591 A/D on its bus.

The real driver (:mod:`rigconsole.hardware.bv4221`) talks to it through a
:class:`~rigconsole.sim.pty_bridge.PtyBridge` exactly as to the hardware. What it implements
(HARDWARE.md §3.4-3.5; details the public sources leave open are marked *emulator choice*):

* **Baud lock**: after power-on everything is ignored until a CR; then the BV4221 answers
  ``"\\r\\n"`` and the prompt.
* **Prompt**: ``0x<addr>>``, the current 8-bit slave address in two lower-case hex digits,
  e.g. ``0x90>`` (ByVac's text shows ``0x42>`` for hex mode). Power-on address 0x42 (ByVac's
  default device).
* **Echo** (*emulator choice*, a terminal-style device): each character is echoed as it
  arrives, CR as CR LF.
* **Commands**, one line each, ended by CR (LF ignored): ``A<hex>`` alone on a line sets the
  slave address (``A90``); otherwise I2C tokens separated by spaces: ``s`` (start + write
  address), hex bytes (1-2 digits, no ``0x``), ``r`` (repeated start + read address), ``g-N``
  (read N bytes, N in hex as everything in hex mode), ``p`` (stop).
* **Reply**: the bytes read by the line's ``g-N`` tokens as two-digit upper-case hex
  separated by spaces, on one line ended by CR LF (*emulator choice*); then the prompt.
* **Errors** (*emulator choice*), each on its own line, the rest of the command line dropped
  and a stop sent: ``ERR NACK 0x92`` when nothing acknowledges an address or byte,
  ``ERR SYNTAX <token>`` for a token it does not understand or one out of place.

The PCF8591 at ``adc_address``: the first byte written after its address is the control byte
(bits 1-0 channel, bit 2 auto-increment, bits 5-4 input mode, bit 6 analog output enable).
Bits 7 and 3 must be 0 and only mode 00 (four single-ended inputs) is emulated; other control
bytes are NACKed, stricter than the chip, so a driver bug shows. Reading: a conversion runs
while each byte is sent, so the first byte of a read is the *previous* conversion (0x80 after
power-on) and each further byte is a new 8-bit conversion of ``voltage_source(channel)``
against ``vref_v`` (code = round(V / vref * 256), clamped to 0..255).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

from rigconsole.clock import Clock

log = logging.getLogger(__name__)

POWER_ON_ADDRESS = 0x42
POWER_ON_CONVERSION = 0x80
_CONTROL_FORBIDDEN = 0x88  # bits 7 and 3
_CONTROL_MODE = 0x30  # bits 5-4


class _NackError(Exception):
    def __init__(self, address: int) -> None:
        super().__init__(f"ERR NACK 0x{address:02x}")


class _TokenError(Exception):
    def __init__(self, token: str) -> None:
        super().__init__(f"ERR SYNTAX {token}")


class Bv4221Emulator:
    """BV4221 + PCF8591. ``receive`` takes host bytes and returns the device's reply bytes."""

    def __init__(
        self,
        voltage_source: Callable[[int], float],
        clock: Clock,
        *,
        adc_address: int = 0x90,
        vref_v: float = 5.0,
    ) -> None:
        if not 0 <= adc_address <= 0xFE or adc_address & 1:
            raise ValueError("adc_address is the 8-bit (even) write address")
        if vref_v <= 0:
            raise ValueError("vref_v must be positive")
        self.voltage_source = voltage_source
        self.clock = clock
        self.adc_address = adc_address
        self.vref_v = vref_v
        self._lock = threading.Lock()
        self._silent = False
        self._line = bytearray()
        self._reset()

    # ---- test controls -------------------------------------------------------------------
    def power_cycle(self) -> None:
        """Back to power-on: baud not locked, address 0x42, conversion register 0x80."""
        with self._lock:
            self._reset()

    def _reset(self) -> None:
        self._locked = False
        self._line.clear()
        self.address = POWER_ON_ADDRESS
        self.control_byte = 0x00
        self.last_conversion = POWER_ON_CONVERSION
        self.last_conversion_s: float | None = None
        self.conversions = 0
        self._bus: str | None = None  # None idle, "write" or "read" after an ACKed address
        self._written = 0

    def fail_silently(self, silent: bool) -> None:
        """While True the device swallows everything and answers nothing (a dead link)."""
        with self._lock:
            self._silent = silent
            self._line.clear()

    # ---- host side -----------------------------------------------------------------------
    def receive(self, data: bytes) -> bytes:
        with self._lock:
            if self._silent:
                return b""
            out = bytearray()
            for byte in data:
                out += self._byte(byte)
            return bytes(out)

    def _byte(self, byte: int) -> bytes:
        if byte == 0x0D:  # CR
            if not self._locked:
                self._locked = True
                log.debug("bv4221 emulator: baud locked")
                return b"\r\n" + self._prompt()
            line = self._line.decode("ascii", "replace")
            self._line.clear()
            return b"\r\n" + self._execute(line) + self._prompt()
        if not self._locked or byte == 0x0A:
            return b""
        self._line.append(byte)
        return bytes([byte])

    def _prompt(self) -> bytes:
        return f"0x{self.address:02x}>".encode("ascii")

    def _execute(self, line: str) -> bytes:
        tokens = line.split()
        if not tokens:
            return b""
        if len(tokens) == 1 and tokens[0][:1] in ("A", "a") and len(tokens[0]) > 1:
            try:
                self.address = int(tokens[0][1:], 16) & 0xFF
            except ValueError:
                return f"{_TokenError(tokens[0])}\r\n".encode("ascii")
            return b""
        read: list[int] = []
        try:
            for token in tokens:
                self._token(token, read)
        except (_NackError, _TokenError) as exc:
            self._bus = None
            log.debug("bv4221 emulator: %s (line %r)", exc, line)
            return f"{exc}\r\n".encode("ascii")
        if not read:
            return b""
        return (" ".join(f"{b:02X}" for b in read) + "\r\n").encode("ascii")

    # ---- the I2C bus -------------------------------------------------------------------------
    def _token(self, token: str, read: list[int]) -> None:
        t = token.lower()
        if t == "s":
            self._start(self.address & 0xFE)
        elif t == "r":
            self._start(self.address | 0x01)
        elif t == "p":
            self._bus = None
        elif t.startswith("g-"):
            if self._bus != "read":
                raise _TokenError(token)
            try:
                count = int(t[2:], 16)
            except ValueError:
                raise _TokenError(token) from None
            if not 1 <= count <= 0xFF:
                raise _TokenError(token)
            read.extend(self._read_byte() for _ in range(count))
        elif 1 <= len(t) <= 2 and all(c in "0123456789abcdef" for c in t):
            if self._bus != "write":
                raise _TokenError(token)
            self._write_byte(int(t, 16))
        else:
            raise _TokenError(token)

    def _start(self, address: int) -> None:
        self._bus = None
        if address & 0xFE != self.adc_address:
            raise _NackError(address)
        self._bus = "read" if address & 1 else "write"
        self._written = 0

    def _write_byte(self, value: int) -> None:
        if self._written == 0:
            if value & _CONTROL_FORBIDDEN or value & _CONTROL_MODE:
                log.warning("bv4221 emulator: PCF8591 control byte 0x%02x refused", value)
                raise _NackError(value)
            self.control_byte = value
        # later bytes would set the DAC output; nothing here reads it
        self._written += 1

    def _read_byte(self) -> int:
        """Send the held conversion while converting the selected channel (PCF8591 timing)."""
        sent = self.last_conversion
        channel = self.control_byte & 0x03
        self.last_conversion = self._convert(channel)
        self.last_conversion_s = self.clock.now()
        self.conversions += 1
        if self.control_byte & 0x04:  # auto-increment
            self.control_byte = (self.control_byte & ~0x03) | ((channel + 1) & 0x03)
        return sent

    def _convert(self, channel: int) -> int:
        voltage_v = float(self.voltage_source(channel))
        if voltage_v != voltage_v:  # NaN: a floating input reads as anything; say 0
            voltage_v = 0.0
        return min(max(round(voltage_v / self.vref_v * 256.0), 0), 255)
