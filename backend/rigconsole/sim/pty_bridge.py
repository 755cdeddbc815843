"""Connect a byte-level device emulator to a pseudo-terminal, so the *real* pyserial driver
opens the pty's slave path exactly as it would open /dev/ttyUSB0.

The emulator is any object with ``receive(data: bytes) -> bytes``: bytes written by the driver
go in, the device's reply bytes come out (possibly empty). A background thread pumps the pty.
"""

from __future__ import annotations

import contextlib
import logging
import os
import select
import termios
import threading
import tty
from typing import Protocol

log = logging.getLogger(__name__)


class ByteEmulator(Protocol):
    def receive(self, data: bytes) -> bytes:
        """Feed bytes from the host; return bytes the device sends back."""
        ...


class PtyBridge:
    """Runs ``emulator`` behind a pty. ``port`` is the path to hand to ``serial.Serial``."""

    def __init__(self, emulator: ByteEmulator, name: str = "device") -> None:
        self.emulator = emulator
        self.name = name
        self.port = ""
        self._open()

    def _open(self) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        attrs = termios.tcgetattr(self._slave)
        attrs[3] &= ~termios.ECHO
        termios.tcsetattr(self._slave, termios.TCSANOW, attrs)
        self.port = os.ttyname(self._slave)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"pty-{self.name}", daemon=True)
        self._thread.start()

    @property
    def plugged(self) -> bool:
        return not self._stop.is_set()

    def unplug(self) -> None:
        """Simulation: pull the cable. The pty goes away (a driver holding it gets an error);
        :meth:`replug` makes a new one at a new ``port`` path."""
        self.close()

    def replug(self) -> None:
        if not self.plugged:
            self._open()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self._master], [], [], 0.05)
            except (OSError, ValueError):
                return
            if not ready:
                continue
            try:
                data = os.read(self._master, 4096)
            except OSError:
                return
            if not data:
                continue
            try:
                reply = self.emulator.receive(data)
            except Exception:  # a device that crashes answers nothing; the pump lives on
                log.exception("%s emulator failed on %r", self.name, data[:32])
                continue
            if reply:
                with contextlib.suppress(OSError):
                    os.write(self._master, reply)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        for fd in (self._master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)

    def __enter__(self) -> PtyBridge:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
