"""A byte-level emulator of the Intelitek Controller-USB (HARDWARE.md §1.7-1.8): it answers the
same 64-byte messages (hardware/er4u_wire.py) as the driver's notion of the real controller.

Per axis a simulated motor tracks the setpoint it plays (first-order tracking, a speed limit,
mechanical stops), behind a relative encoder that reads 0 at power-up until ``H`` (set
position) defines its count; home microswitches over a window of counts; setpoint (``0D``)
messages queue while control is on and one is played per PC period (parameter 8), so the
echoed message id is the newest consumed one; ``G`` clears the queue. Emergency, impact, a
jammed motor, a hand move with control off, a silent controller and an unplugged cable are
there on demand. Malformed messages are counted in ``protocol_errors`` and get no answer (the
host's read times out): what the real controller does with them is not known.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from dataclasses import dataclass

import numpy as np

from rigconsole.clock import Clock
from rigconsole.config import ArmConfig
from rigconsole.er4u_config import Er4uConfig
from rigconsole.hardware import er4u_wire as w
from rigconsole.hardware.er4u_link import LinkLost, LinkTimeout

_TAU_S = 0.03  # the controller's position loop, as a first-order lag
_MAX_SUBSTEPS = 400
VERSION = 0x0102  # what ``r`` answers here (the real firmware's number is unknown)


@dataclass
class EmulatedAxis:
    true_counts: float  # position in the count frame a correct homing gives
    speed_max_counts_s: float
    stop_min: float  # mechanical stops (true frame)
    stop_max: float
    enc_offset: float = 0.0  # reported = true - offset; set so it reads 0 at power-up
    target: float = 0.0  # the played setpoint (reported frame)
    switch_lo: float = math.inf  # home switch window (true frame); empty without a switch
    switch_hi: float = -math.inf
    jammed: bool = False

    @property
    def reported(self) -> float:
        return self.true_counts - self.enc_offset


class ControllerUsbEmulator:
    def __init__(self, axes: list[EmulatedAxis], clock: Clock) -> None:
        self.axes = axes + [EmulatedAxis(0.0, 1.0, 0.0, 0.0) for _ in range(w.NAXES - len(axes))]
        for ax in self.axes:
            ax.enc_offset, ax.target = ax.true_counts, 0.0
        self.clock = clock
        self.period_s = 0.016
        self.control_mask = 0
        self.queue: deque[tuple[int, tuple[int, ...]]] = deque()
        self.last_received_id = 0
        self.last_consumed_id = 0
        self.emergency = False
        self.impact = 0
        self.protocol_errors = 0
        # the newest parsed OUT messages, for tests and check-arm (bounded for a long run)
        self.messages: deque[w.OutMessage] = deque(maxlen=20000)
        self.unplugged = False
        self.silent = False
        self._reply: bytes | None = None
        self._last_command = 0
        self._t = clock.now()
        self._t_play = self._t
        self._lock = threading.RLock()

    @classmethod
    def from_config(cls, arm: ArmConfig, er4u: Er4uConfig, clock: Clock, *, seed: int = 0
                    ) -> ControllerUsbEmulator:  # fmt: skip
        """The arm near its home pose at power-up, each motor short of its home switch in the
        search direction; the gripper half open."""
        rng = np.random.default_rng(seed)
        axes: list[EmulatedAxis] = []
        for m in er4u.motors:
            edge = float(m.home_offset_counts)  # the switch edge is where the count is defined
            width = 300.0
            start = edge - m.home_search_dir * float(rng.uniform(150.0, 900.0))
            lo, hi = sorted((edge, edge + m.home_search_dir * width))
            stops = (m.enc_min_counts - 500.0, m.enc_max_counts + 500.0)
            axes.append(EmulatedAxis(start, 6500.0, *stops, switch_lo=lo, switch_hi=hi))
        g = er4u.gripper
        closed = float(g.closed_counts)
        axes.append(EmulatedAxis(closed + 1500.0, 15000.0, closed, g.enc_max_counts + 0.0))
        return cls(axes, clock)

    # ---- the link (called by sim/er4u_link.py) --------------------------------------------
    def receive(self, data: bytes) -> None:
        with self._lock:
            if self.unplugged:
                raise LinkLost("the controller is unplugged")
            self._advance()
            if self._reply is not None:  # lock-step broken: the last answer was never read
                self.protocol_errors += 1
                self._reply = None
            try:
                msg = w.OutMessage.decode(bytes(data))
            except w.ProtocolError:
                self.protocol_errors += 1
                return
            if msg.command not in w.KNOWN_COMMANDS:
                self.protocol_errors += 1
                return
            self.messages.append(msg)
            self.last_received_id = msg.msg_id
            self._last_command = msg.command
            result = self._execute(msg)
            self._reply = self._status(result)

    def reply(self) -> bytes:
        with self._lock:
            if self.unplugged:
                raise LinkLost("the controller is unplugged")
            if self.silent or self._reply is None:
                raise LinkTimeout("no reply from the controller")
            out, self._reply = self._reply, None
            return out

    # ---- commands ------------------------------------------------------------------------
    def _execute(self, msg: w.OutMessage) -> int:
        cmd, mask = msg.command, msg.mask
        if cmd == w.NOOP:
            if self.control_mask:
                self.queue.append((msg.msg_id, msg.setpoints))
            else:
                self.last_consumed_id = msg.msg_id
        elif cmd in (w.CLEAR, w.STOP):
            self.queue.clear()
        elif cmd == w.RESET:
            self.queue.clear()
            self.control_mask = 0
        elif cmd == w.CONTROL_OFF or (cmd == w.MOTORS and msg.arg16 == 0):
            self.control_mask &= ~mask
            self.impact = 0  # reported until the host takes control off (an assumption)
        elif cmd == w.MOTORS:
            self._control_on(mask)
        elif cmd == w.SET_PARAM and msg.arg16 == w.PARAM_PC_PERIOD and msg.arg32 > 0:
            self.period_s = msg.arg32 / 1000.0
        elif cmd == w.SET_POSITION:
            for n in _axes(mask):
                ax = self.axes[n]
                ax.enc_offset = ax.true_counts - msg.arg32
                ax.target = float(msg.arg32)
        elif cmd == w.VERSION:
            return VERSION
        if not self.queue:
            self.last_consumed_id = msg.msg_id
        return 0

    def _control_on(self, mask: int) -> None:
        if self.emergency:
            return  # the e-stop keeps the drives off
        for n in _axes(mask & ~self.control_mask):
            self.axes[n].target = round(self.axes[n].reported)  # hold where it stands
        self.control_mask |= mask
        self.impact = 0

    def _status(self, result: int) -> bytes:
        home = 0
        for n, ax in enumerate(self.axes):
            if ax.switch_lo <= ax.true_counts <= ax.switch_hi:
                home |= 1 << n
        counts = tuple(round(ax.reported) for ax in self.axes)
        errors = tuple(round(ax.target - ax.reported) if self.control_mask >> n & 1 else 0
                       for n, ax in enumerate(self.axes))  # fmt: skip
        echo = self.last_consumed_id if self.queue else self.last_received_id
        return w.InMessage(echo, self._last_command, self.emergency, home, 0, (0, 0, 0, 0),
                           result, counts, errors, self.impact).encode()  # fmt: skip

    # ---- time ----------------------------------------------------------------------------
    def _advance(self) -> None:
        now = self.clock.now()
        remaining = now - self._t
        if remaining <= 0:
            return
        step = max(self.period_s, remaining / _MAX_SUBSTEPS)
        t = self._t
        while remaining > 1e-12:
            dt = min(step, remaining)
            remaining -= dt
            t += dt
            while self._t_play <= t:
                self._play()
                self._t_play += self.period_s
            self._move(dt)
        self._t = now
        if self._t_play < now - self.period_s:  # idle: keep the play grid near now
            self._t_play = now

    def _play(self) -> None:
        if not self.queue:
            return
        msg_id, setpoints = self.queue.popleft()
        self.last_consumed_id = msg_id
        for n in _axes(self.control_mask):
            self.axes[n].target = float(setpoints[n])

    def _move(self, dt: float) -> None:
        gain = 1.0 - math.exp(-dt / _TAU_S)
        for n, ax in enumerate(self.axes):
            if not self.control_mask >> n & 1 or ax.jammed:
                continue
            err = ax.target + ax.enc_offset - ax.true_counts
            step = max(-ax.speed_max_counts_s * dt, min(ax.speed_max_counts_s * dt, err * gain))
            ax.true_counts = min(ax.stop_max, max(ax.stop_min, ax.true_counts + step))

    # ---- on demand (tests, the simulated rig, check-arm rehearsals) ------------------------
    def set_emergency(self, on: bool) -> None:
        with self._lock:
            self._advance()
            self.emergency = on
            if on:  # the e-stop cuts the drives
                self.control_mask = 0
                self.queue.clear()

    def inject_impact(self, axis: int) -> None:
        with self._lock:
            self._advance()
            self.impact |= 1 << axis

    def jam(self, axis: int, on: bool = True) -> None:
        with self._lock:
            self._advance()
            self.axes[axis].jammed = on

    def push(self, axis: int, delta_counts: float) -> None:
        """Move a motor by hand (only what an unpowered axis allows)."""
        with self._lock:
            self._advance()
            if not self.control_mask >> axis & 1:
                self.axes[axis].true_counts += delta_counts

    def unplug(self) -> None:
        with self._lock:
            self.unplugged = True
            self.control_mask = 0  # the controller drops control when its host is gone
            self.queue.clear()
            self._reply = None

    def replug(self) -> None:
        with self._lock:
            self._advance()
            self.unplugged = False

    def place_true(self, true_counts: list[float]) -> None:
        """Put the motors there (true frame), at rest, holding: the simulation's ``place``."""
        with self._lock:
            self._advance()
            self.queue.clear()
            for ax, c in zip(self.axes, true_counts, strict=False):
                ax.true_counts = c
                ax.target = ax.reported

    def true_counts(self) -> list[float]:
        with self._lock:
            self._advance()
            return [ax.true_counts for ax in self.axes]

    def queued(self) -> int:
        with self._lock:
            self._advance()
            return len(self.queue)


def _axes(mask: int) -> list[int]:
    return [n for n in range(w.NAXES) if mask >> n & 1]


class EmulatorLink:
    """The driver's transport seam (hardware/er4u_link.py) over the emulator: what pyusb's
    bulk write and read would carry."""

    def __init__(self, emulator: ControllerUsbEmulator) -> None:
        self.emulator = emulator
        self.closed = False

    def write(self, data: bytes, timeout_ms: int) -> int:
        if self.closed:
            raise LinkLost("the link is closed")
        self.emulator.receive(bytes(data))
        return len(data)

    def read(self, size: int, timeout_ms: int) -> bytes:
        if self.closed:
            raise LinkLost("the link is closed")
        return self.emulator.reply()[:size]

    def close(self) -> None:
        self.closed = True
