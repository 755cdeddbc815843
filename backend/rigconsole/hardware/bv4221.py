"""Driver for the two GP2D12 range sensors read through a PCF8591 A/D behind a ByVac BV4221
USB-I2C bridge (a virtual COM port), with pyserial.

The BV4221 speaks a line protocol (HARDWARE.md §3.4): after power-on it waits for a CR and
locks to its baud rate, then shows a prompt ``0x<addr>>``; ``A<addr>`` sets the 8-bit slave
address; ``s 40 r g-2 p`` starts, writes the PCF8591 control byte (0x40 = analog output on,
channel 0), restarts for reading, reads two bytes and stops. The PCF8591 sends its *previous*
conversion first (§3.5), so the driver keeps the second byte. Replies are parsed loosely: an
echo of the command is skipped, any line starting ``ERR`` or containing ``NACK`` is a refusal.

Every public method is thread-safe; ``stop`` and ``close`` never raise.
"""

from __future__ import annotations

import contextlib
import logging
import re
import threading
import time
from typing import Any

import serial

from rigconsole.hardware.errors import DeviceError, DeviceRefused, DeviceTimeout, NotReady

log = logging.getLogger(__name__)

DEVICE = "bv4221"
_PROMPT = re.compile(rb"0x([0-9a-fA-F]{1,2})>\s*$")
_HEX = re.compile(r"^[0-9a-fA-F]{1,2}$")
# PCF8591 control byte: bit 6 analog output enable (keeps the oscillator running), single-ended
_CONTROL = 0x40
# the longest a single read() blocks, so the driver notices its own deadline promptly
_POLL_S = 0.02


class Bv4221RangePair:
    """Two range sensors on PCF8591 ``channels`` (left, right); satisfies ``RangeSensorPair``."""

    def __init__(
        self,
        port: str,
        *,
        baud: int = 38400,
        timeout_s: float = 0.5,
        adc_address: int = 0x90,
        channels: tuple[int, ...] = (0, 1),
        vref_v: float = 5.0,
    ) -> None:
        if len(channels) != 2 or any(not 0 <= ch <= 3 for ch in channels):
            raise ValueError("channels must be two PCF8591 inputs in 0..3")
        if not 0 <= adc_address <= 0xFE or adc_address & 1:
            raise ValueError("adc_address is the 8-bit (even) write address")
        if timeout_s <= 0 or vref_v <= 0:
            raise ValueError("timeout_s and vref_v must be positive")
        self.port = port
        self.baud = baud
        self.timeout_s = timeout_s
        self.adc_address = adc_address
        self.channels = (channels[0], channels[1])
        self.vref_v = vref_v
        self._lock = threading.RLock()
        self._serial: Any = None

    @property
    def connected(self) -> bool:
        return self._serial is not None

    # ---- RangeSensorPair -----------------------------------------------------------------
    def connect(self) -> None:
        """Open the port, lock the BV4221's baud rate, select the A/D and read it once.

        Raises DeviceTimeout when no prompt comes, DeviceRefused when the A/D does not answer
        or the reply makes no sense, DeviceError when the port cannot be opened.
        """
        with self._lock:
            self.close()
            try:
                self._serial = serial.Serial(
                    self.port,
                    self.baud,
                    timeout=min(_POLL_S, self.timeout_s),
                    write_timeout=self.timeout_s,
                )
            except (serial.SerialException, OSError, ValueError) as exc:
                raise DeviceError(DEVICE, f"cannot open {self.port}: {exc}") from exc
            try:
                self._command("")  # the first CR locks the baud rate and brings the prompt
                _, address = self._command(f"A{self.adc_address:02x}")
                if address != self.adc_address:
                    raise DeviceRefused(
                        DEVICE,
                        f"address 0x{self.adc_address:02x} not taken (prompt 0x{address:02x})",
                    )
                self._read_code(self.channels[0])  # the A/D answers, and its register is primed
            except DeviceError:
                self.close()
                raise
            log.info("bv4221 on %s: PCF8591 at 0x%02x ready", self.port, self.adc_address)

    def read_voltages(self) -> tuple[float, float]:
        """One fresh conversion of each sensor's output, volts (code * vref / 256)."""
        with self._lock:
            if self._serial is None:
                raise NotReady(DEVICE, "not connected")
            left, right = (self._read_code(ch) for ch in self.channels)
            return left * self.vref_v / 256.0, right * self.vref_v / 256.0

    def read_code(self, channel: int) -> int:
        """The raw 8-bit conversion of one PCF8591 input."""
        with self._lock:
            if self._serial is None:
                raise NotReady(DEVICE, "not connected")
            return self._read_code(channel)

    def stop(self) -> None:
        """The sensors are passive: nothing to halt. Idempotent, never raises."""

    def close(self) -> None:
        """Close the port. Idempotent, never raises."""
        with self._lock:
            port, self._serial = self._serial, None
            if port is not None:
                with contextlib.suppress(Exception):
                    port.close()

    # ---- protocol ------------------------------------------------------------------------
    def _read_code(self, channel: int) -> int:
        command = f"s {_CONTROL | channel:02x} r g-2 p"
        lines, _ = self._command(command)
        tokens = " ".join(lines).split()
        if len(tokens) != 2 or not all(_HEX.match(t) for t in tokens):
            raise DeviceRefused(DEVICE, f"{command!r}: unexpected reply {lines!r}")
        return int(tokens[1], 16)  # the first byte is the previous conversion

    def _command(self, command: str) -> tuple[list[str], int]:
        """Send one command line; return the reply lines (without the echo) and the prompt's
        address. Raises DeviceTimeout, DeviceRefused (an error line) or DeviceError (I/O)."""
        port = self._serial
        try:
            port.reset_input_buffer()
            port.write(command.encode("ascii") + b"\r")
            reply, address = self._read_until_prompt(command)
        except serial.SerialTimeoutException as exc:
            raise DeviceTimeout(DEVICE, f"write of {command!r} timed out") from exc
        except (serial.SerialException, OSError) as exc:
            self.close()
            raise DeviceError(DEVICE, f"serial I/O failed: {exc}") from exc
        lines = [ln.strip() for ln in reply.replace("\r", "\n").split("\n")]
        lines = [ln for ln in lines if ln and ln != command.strip()]
        for line in lines:
            if line.upper().startswith("ERR") or "NACK" in line.upper():
                log.warning("bv4221: %r refused: %s", command, line)
                raise DeviceRefused(DEVICE, f"{command!r}: {line}")
        return lines, address

    def _read_until_prompt(self, command: str) -> tuple[str, int]:
        port = self._serial
        buffer = bytearray()
        deadline = time.monotonic() + self.timeout_s
        while True:
            match = _PROMPT.search(buffer)
            if match:
                return buffer[: match.start()].decode("ascii", "replace"), int(match.group(1), 16)
            if time.monotonic() > deadline:
                raise DeviceTimeout(
                    DEVICE, f"no prompt within {self.timeout_s} s after {command!r}"
                )
            waiting = port.in_waiting
            buffer += port.read(waiting if waiting else 1)
