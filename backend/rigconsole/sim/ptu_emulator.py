"""Byte-level emulator of the Directed Perception PTU-D46 ASCII protocol (HARDWARE.md section 2).

Bytes from the host go into :meth:`PtuD46Emulator.receive`; the unit's reply bytes come out, so
the real serial driver runs unchanged behind a :class:`~rigconsole.sim.pty_bridge.PtyBridge`.

Motion is physically timed and evaluated lazily from ``clock.now()``: each axis holds a
piecewise constant-acceleration profile (stepper trapezoid: speeds up to the base speed change
instantly, above it they ramp at the configured acceleration). A position query at any clock
time reads the profile. Commands that wait (``A``, ``R``, anything during a power-up reset) block
on ``clock.sleep``, so a ManualClock jumps and a ScaledClock sleeps a scaled amount.

Choices where the manual is silent (documented here, not guessed silently):

* ``!P``/``!T`` limit notices are prefixed to the next reply, inline, like ``!T!T!P!P*``.
* Position commands are accepted in velocity mode (``CV``) and run at the position-mode speed.
* Switching ``CI``/``CV`` halts both axes; ``I`` drops slaved targets not yet released by ``A``.
* With limits disabled (``LD``) an axis stops at a hard stop ``hard_stop_margin`` positions past
  the soft limit and prints its notice; in velocity mode with limits enabled it stops quietly at
  the soft limit.
"""

from __future__ import annotations

import copy
import math
import random
import re
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from rigconsole.clock import Clock
from rigconsole.sim.ptu_motion import Plan, Segment, clamp

_TOKEN = re.compile(r"([A-Z]+)(.*)")
_INT = re.compile(r"[-+]?\d+")
_CRLF = b"\r\n"
_EPS = 1e-9
_MAX_TOKEN = 64
# the last command tokens kept for tests; the device poller sends several a second for as long
# as the console runs, so 10,000 took ~25 min to fill and showed as RSS growth in a soak
COMMANDS_KEPT = 1_000
_POWER_WORDS = {"R": "REGULAR", "H": "HIGH", "L": "LOW", "O": "OFF"}


class _CommandError(Exception):
    """A command the unit refuses; the message is the text after ``! ``."""


@dataclass
class _AxisSettings:
    speed: int
    base: int
    accel: int
    upper: int
    lower: int


@dataclass
class _Settings:
    """What ``DS`` saves and a power cycle restores."""

    axes: dict[str, _AxisSettings]
    echo: bool
    verbose: bool
    limits: bool
    reset_axes: str  # "E" both, "P" pan only, "T" tilt only, "D" none


class _Axis:
    def __init__(self, letter: str, lo: int, hi: int, t_s: float) -> None:
        self.letter, self.name, self.lo, self.hi = letter, {"P": "Pan", "T": "Tilt"}[letter], lo, hi
        self.rest_at(0.0, t_s)
        self.power = {"H": "R", "M": "R"}

    def rest_at(self, p: float, t_s: float) -> None:
        self.segments = [Segment(t_s, p, 0.0, 0.0, math.inf)]
        self.target, self.velocity, self.velocity_goal = round(p), 0, False
        self.pending: int | None = None
        self.hit_at_s: float | None = None

    def state(self, t_s: float) -> tuple[float, float]:
        seg = next((s for s in reversed(self.segments) if s.t0_s <= t_s), self.segments[0])
        return seg.at(t_s)

    def position(self, t_s: float) -> int:
        return round(self.state(t_s)[0])

    def done_at_s(self) -> float:
        last = self.segments[-1]
        return last.t0_s if last.v0 == 0 else math.inf


class PtuD46Emulator:
    """The PTU-D46 behind its serial port. Limits and rates in positions, positions/s (/s^2).

    Fault injection: :meth:`fail_silently`, :meth:`fail_garbage`, :meth:`power_cycle`.
    ``commands`` records the last ``COMMANDS_KEPT`` command tokens received (for tests).
    """

    def __init__(
        self,
        clock: Clock,
        *,
        pan_limits: tuple[int, int] = (-3090, 3090),
        tilt_limits: tuple[int, int] = (-907, 604),
        resolution_arcsec: float = 185.1428,
        speed_pos_s: int = 1000,
        base_speed_pos_s: int = 1000,
        accel_pos_s2: int = 2000,
        upper_speed_pos_s: int = 2902,
        lower_speed_pos_s: int = 31,
        min_speed_pos_s: int = 31,
        hard_stop_margin: int = 60,
        echo: bool = True,
        verbose: bool = True,
        firmware: str = "v2.14.0",
        supply_v: float = 30.0,
        temperature_f: float = 86.0,
        seed: int = 0,
    ) -> None:
        self._clock = clock
        self._lock = threading.RLock()
        self.resolution_arcsec = resolution_arcsec
        self.min_speed_pos_s, self.hard_stop_margin = min_speed_pos_s, hard_stop_margin
        self.firmware, self.supply_v, self.temperature_f = firmware, supply_v, temperature_f
        rates = (speed_pos_s, base_speed_pos_s, accel_pos_s2, upper_speed_pos_s, lower_speed_pos_s)
        self._factory = _Settings(
            {"P": _AxisSettings(*rates), "T": _AxisSettings(*rates)}, echo, verbose, True, "E"
        )
        self._settings = copy.deepcopy(self._factory)
        self._saved = copy.deepcopy(self._factory)
        now = clock.now()
        self._axes = {"P": _Axis("P", *pan_limits, now), "T": _Axis("T", *tilt_limits, now)}
        self._velocity_mode = self._slaved = self._silent = self._garbage = False
        self._busy_until_s = now
        self._buf = bytearray()
        self._pending_out = bytearray()
        self._rng = random.Random(seed)
        self.commands: deque[str] = deque(maxlen=COMMANDS_KEPT)
        self._axis_ops: dict[str, Callable[[_Axis, int | None], str]] = {
            "P": self._op_position, "O": self._op_offset, "S": self._op_speed,
            "A": self._op_accel, "B": self._op_base, "U": self._op_upper, "L": self._op_lower,
            "N": self._op_min, "X": self._op_max, "R": self._op_resolution,
        }  # fmt: skip
        self._globals: dict[str, Callable[[], str]] = {
            "L": lambda: self._flag("limits", "Limit bounds are", "ENABLED", "DISABLED"),
            "LE": lambda: self._set("limits", True), "LD": lambda: self._set("limits", False),
            "E": lambda: self._flag("echo", "Echoing is", "ON", "OFF"),
            "EE": lambda: self._set("echo", True), "ED": lambda: self._set("echo", False),
            "F": lambda: self._flag("verbose", "Feedback is", "VERBOSE", "TERSE"),
            "FV": lambda: self._set("verbose", True), "FT": lambda: self._set("verbose", False),
            "C": self._query_mode, "CI": lambda: self._set_mode(False),
            "CV": lambda: self._set_mode(True), "I": self._immediate, "S": self._slave,
            "A": self._await, "H": lambda: self._halt("PT"), "HP": lambda: self._halt("P"),
            "HT": lambda: self._halt("T"), "R": self._reset, "V": self._version,
            "RE": lambda: self._reset_axes("E"), "RP": lambda: self._reset_axes("P"),
            "RT": lambda: self._reset_axes("T"), "RD": lambda: self._reset_axes("D"),
            "O": lambda: self._ok(f"{self.supply_v:g} VDC @ {self.temperature_f:g} degF",
                                  f"Input {self.supply_v:g} VDC @ {self.temperature_f:g} degF"),
            "DS": self._save, "DR": lambda: self._restore(self._saved),
            "DF": lambda: self._restore(self._factory),
        }  # fmt: skip

    # ---- fault injection and inspection -------------------------------------------------------

    def fail_silently(self, on: bool = True) -> None:
        """Stop answering: input is swallowed, nothing comes back (a dead or unplugged unit)."""
        with self._lock:
            self._silent = on

    def fail_garbage(self, on: bool = True) -> None:
        """Answer every write with line noise (non-ASCII bytes) and execute nothing."""
        with self._lock:
            self._garbage = on

    def power_cycle(self) -> None:
        """Switch off and on: saved defaults, faults cleared, power-up reset, banner on next reply.

        Input arriving during the power-up reset waits (in clock time) until it has finished.
        """
        with self._lock:
            self._silent = self._garbage = self._velocity_mode = self._slaved = False
            self._buf.clear()
            self._settings = copy.deepcopy(self._saved)
            axes, duration_s = self._reset_plan()
            self._busy_until_s = self._clock.now() + duration_s
            for axis in self._axes.values():
                axis.rest_at(0.0, self._busy_until_s)
            notices = "".join(f"!{a.letter}!{a.letter}" for a in axes)
            self._pending_out = bytearray(f"{self._banner()}\r\n{notices}\r\n".encode("ascii"))

    def positions(self) -> tuple[int, int]:
        """(pan, tilt) as the unit would report them now, in positions."""
        with self._lock:
            now = self._clock.now()
            return self._axes["P"].position(now), self._axes["T"].position(now)

    def position_rad(self) -> tuple[float, float]:
        """The true (pan_rad, tilt_rad) now, unquantized: the simulated head's pose."""
        with self._lock:
            now = self._clock.now()
            rad_per_position = math.radians(self.resolution_arcsec / 3600.0)
            pan, tilt = (self._axes[k].state(now)[0] * rad_per_position for k in "PT")
            return pan, tilt

    # ---- bytes in, bytes out ------------------------------------------------------------------

    def receive(self, data: bytes) -> bytes:
        # input during a power-up reset waits until it has finished, without the lock: the
        # scenario's controls (a fault, another power cycle) must not wait for the reset
        while True:
            with self._lock:
                wait_s = self._busy_until_s - self._clock.now()
                if wait_s <= 0:
                    return self._answer(data)
            self._clock.sleep(wait_s)

    def _answer(self, data: bytes) -> bytes:
        """The reply to ``data`` (the unit idle); under the lock."""
        if self._silent:
            return b""
        if self._garbage:
            n = max(8, len(data))
            return bytes(self._rng.randrange(0x80, 0x100) for _ in range(n)) + _CRLF
        out, self._pending_out = self._pending_out, bytearray()
        for byte in data:
            if self._settings.echo:
                out.append(byte)
            if byte in b" \r":
                token = self._buf.decode("latin-1")
                self._buf.clear()
                if token:
                    out += self._execute(token)
            elif byte != 0x0A and len(self._buf) < _MAX_TOKEN:
                self._buf.append(byte)
        return bytes(out)

    def _execute(self, token: str) -> bytes:
        self.commands.append(token)
        try:
            text = self._dispatch(token.upper())
        except _CommandError as exc:
            text = f"! {exc}"
        return (self._notices() + text).encode("latin-1") + _CRLF

    def _dispatch(self, token: str) -> str:
        match = _TOKEN.fullmatch(token)
        if match is None:
            raise _CommandError("Illegal command")
        name, arg_text = match.groups()
        if name[:2] in ("PH", "PM", "TH", "TM") and len(name) <= 3 and not arg_text:
            return self._power(self._axes[name[0]], name[1], name[2:])
        if len(name) == 2 and name[0] in "PT" and name[1] in self._axis_ops:
            return self._axis_ops[name[1]](self._axes[name[0]], _arg(arg_text))
        handler = self._globals.get(name)
        if handler is None:
            raise _CommandError("Illegal command")
        if arg_text:
            raise _CommandError("Illegal argument")
        return handler()

    def _ok(self, value: object = None, verbose: str | None = None) -> str:
        if self._settings.verbose and verbose is not None:
            return f"* {verbose}"
        return "*" if value is None else f"* {value}"

    def _notices(self) -> str:
        now, text = self._clock.now(), ""
        for axis in self._axes.values():
            if axis.hit_at_s is not None and axis.hit_at_s <= now:
                text, axis.hit_at_s = text + f"!{axis.letter}", None
        return text

    # ---- motion -------------------------------------------------------------------------------

    def _plan(self, axis: _Axis) -> Plan:
        now = self._clock.now()
        cfg = self._settings.axes[axis.letter]
        return Plan(now, *axis.state(now), float(cfg.base), float(cfg.accel))

    def _install(self, axis: _Axis, segments: list[Segment]) -> None:
        soft = self._settings.limits and axis.velocity_goal
        margin = 0 if soft else self.hard_stop_margin
        segments, hit_s = clamp(segments, axis.lo - margin, axis.hi + margin)
        axis.segments, axis.hit_at_s = segments, None if soft else hit_s

    def _start_move(self, axis: _Axis, target: int) -> None:
        plan = self._plan(axis)
        plan.move_to(float(target), float(self._settings.axes[axis.letter].speed))
        axis.target, axis.velocity, axis.velocity_goal = target, 0, False
        self._install(axis, plan.finish())

    def _drive(self, axis: _Axis, velocity: int) -> None:
        plan = self._plan(axis)
        plan.change_speed(float(velocity))
        axis.velocity, axis.velocity_goal = velocity, velocity != 0
        self._install(axis, plan.finish(snap=True))

    def _command_target(self, axis: _Axis, target: int) -> None:
        if self._settings.limits and target > axis.hi:
            raise _CommandError(f"Maximum allowable {axis.name} position is {axis.hi}")
        if self._settings.limits and target < axis.lo:
            raise _CommandError(f"Minimum allowable {axis.name} position is {axis.lo}")
        if self._slaved:
            axis.pending = target
        else:
            self._start_move(axis, target)

    def _halt(self, letters: str) -> str:
        for letter in letters:
            axis = self._axes[letter]
            self._drive(axis, 0)
            axis.pending, axis.target = None, round(axis.segments[-1].p0)
        return self._ok()

    def _await(self) -> str:
        for axis in self._axes.values():
            if axis.pending is not None:
                self._start_move(axis, axis.pending)
                axis.pending = None
        now = self._clock.now()
        done_s = max([a.done_at_s() for a in self._axes.values() if not a.velocity_goal] + [now])
        if done_s > now:
            self._clock.sleep(done_s - now)
        return self._ok()

    def _reset_plan(self) -> tuple[list[_Axis], float]:
        """Axes the reset runs (tilt first) and its duration: each to both limits and home."""
        letters = {"E": "TP", "P": "P", "T": "T", "D": ""}[self._settings.reset_axes]
        axes, duration_s = [self._axes[letter] for letter in letters], 0.0
        for axis in axes:
            cfg = self._settings.axes[axis.letter]
            plan = Plan(0.0, axis.state(self._clock.now())[0], 0.0, cfg.base, cfg.accel)
            for target in (axis.hi, axis.lo, 0):
                plan.move_to(float(target), float(cfg.speed))
            duration_s += plan.t_s
        return axes, duration_s

    def _reset(self) -> str:
        axes, duration_s = self._reset_plan()
        self._clock.sleep(duration_s)
        for axis in axes:
            axis.rest_at(0.0, self._clock.now())
        return "".join(f"!{a.letter}!{a.letter}" for a in axes) + "*"

    # ---- axis commands ------------------------------------------------------------------------

    def _op_position(self, axis: _Axis, arg: int | None) -> str:
        if arg is None:
            pos = axis.position(self._clock.now())
            return self._ok(pos, f"Current {axis.name.lower()} position is {pos}")
        self._command_target(axis, arg)
        return self._ok()

    def _op_offset(self, axis: _Axis, arg: int | None) -> str:
        pos = axis.position(self._clock.now())
        if arg is None:
            offset = (axis.target if axis.pending is None else axis.pending) - pos
            return self._ok(offset, f"Current {axis.name.lower()} offset is {offset}")
        self._command_target(axis, pos + arg)
        return self._ok()

    def _op_speed(self, axis: _Axis, arg: int | None) -> str:
        cfg = self._settings.axes[axis.letter]
        if arg is None:
            speed = axis.velocity if self._velocity_mode else cfg.speed
            return self._ok(speed, f"Current {axis.name} speed is {speed} positions/sec")
        if arg < 0 and not self._velocity_mode:
            raise _CommandError("Illegal argument")
        if abs(arg) > cfg.upper:
            raise _CommandError(f"{axis.name} speed cannot exceed {cfg.upper} positions/sec")
        if abs(arg) < cfg.lower and not (self._velocity_mode and arg == 0):
            raise _CommandError(f"{axis.name} speed cannot be less than {cfg.lower} positions/sec")
        if self._velocity_mode:
            self._drive(axis, arg)
        else:
            cfg.speed = arg
            if not axis.velocity_goal and axis.done_at_s() > self._clock.now():
                self._start_move(axis, axis.target)  # speed changes on the fly
        return self._ok()

    def _rate(self, axis: _Axis, arg: int | None, field: str, text: str, low: int) -> str:
        cfg = self._settings.axes[axis.letter]
        if arg is None:
            value = getattr(cfg, field)
            return self._ok(value, text.format(name=axis.name, value=value))
        if arg < low:
            raise _CommandError("Illegal argument")
        setattr(cfg, field, arg)
        return self._ok()

    def _op_accel(self, axis: _Axis, arg: int | None) -> str:
        return self._rate(axis, arg, "accel", "{name} acceleration is {value} positions/sec^2", 1)

    def _op_base(self, axis: _Axis, arg: int | None) -> str:
        upper = self._settings.axes[axis.letter].upper
        if arg is not None and arg > upper:
            raise _CommandError(f"{axis.name} base speed cannot exceed {upper} positions/sec")
        text = "Current {name} base speed is {value} positions/sec"
        return self._rate(axis, arg, "base", text, 0)

    def _op_upper(self, axis: _Axis, arg: int | None) -> str:
        low = max(self._settings.axes[axis.letter].lower, 1)
        return self._rate(axis, arg, "upper", "Maximum {name} speed is {value} positions/sec", low)

    def _op_lower(self, axis: _Axis, arg: int | None) -> str:
        if arg is not None and arg < self.min_speed_pos_s:
            raise _CommandError(f"Motor speed cannot be less than {self.min_speed_pos_s} pos/sec")
        if arg is not None and arg > self._settings.axes[axis.letter].upper:
            raise _CommandError("Illegal argument")
        return self._rate(axis, arg, "lower", "Minimum {name} speed is {value} positions/sec", 0)

    def _op_min(self, axis: _Axis, arg: int | None) -> str:
        return self._query(arg, axis.lo, f"Minimum {axis.name} position is {axis.lo}")

    def _op_max(self, axis: _Axis, arg: int | None) -> str:
        return self._query(arg, axis.hi, f"Maximum {axis.name} position is {axis.hi}")

    def _op_resolution(self, axis: _Axis, arg: int | None) -> str:
        res = f"{self.resolution_arcsec:.4f}"
        return self._query(arg, res, f"{axis.name} resolution is {res} seconds arc per position")

    def _query(self, arg: int | None, value: object, verbose: str) -> str:
        if arg is not None:
            raise _CommandError("Illegal argument")
        return self._ok(value, verbose)

    def _power(self, axis: _Axis, kind: str, mode: str) -> str:
        word = "hold" if kind == "H" else "move"
        if not mode:
            value = _POWER_WORDS[axis.power[kind]]
            return self._ok(value, f"{axis.name} {word} power mode is {value}")
        if mode not in _POWER_WORDS or (kind == "M" and mode == "O"):
            raise _CommandError("Illegal argument")
        axis.power[kind] = mode
        return self._ok()

    # ---- global commands ----------------------------------------------------------------------

    def _flag(self, name: str, text: str, on: str, off: str) -> str:
        value = on if getattr(self._settings, name) else off
        return self._ok(value, f"{text} {value}")

    def _set(self, name: str, value: bool) -> str:
        setattr(self._settings, name, value)
        return self._ok()

    def _query_mode(self) -> str:
        if self._velocity_mode:
            return self._ok("CV", "Pure velocity control mode")
        return self._ok("CI", "Independent speed control mode")

    def _set_mode(self, velocity: bool) -> str:
        self._halt("PT")
        self._velocity_mode = velocity
        return self._ok()

    def _immediate(self) -> str:
        self._slaved = False
        for axis in self._axes.values():
            axis.pending = None
        return self._ok()

    def _slave(self) -> str:
        self._slaved = True
        return self._ok()

    def _reset_axes(self, which: str) -> str:
        self._settings.reset_axes = which
        return self._ok()

    def _banner(self) -> str:
        return (
            f"Pan-Tilt Controller {self.firmware}, (C)1991-2006 Directed Perception, Inc., "
            "All Rights Reserved"
        )

    def _version(self) -> str:
        return self._ok(self._banner(), self._banner())

    def _save(self) -> str:
        self._saved = copy.deepcopy(self._settings)
        return self._ok()

    def _restore(self, settings: _Settings) -> str:
        self._settings = copy.deepcopy(settings)
        return self._ok()


def _arg(text: str) -> int | None:
    if not text:
        return None
    if _INT.fullmatch(text) is None:
        raise _CommandError("Illegal argument")
    return int(text)
