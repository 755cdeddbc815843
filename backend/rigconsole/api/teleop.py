"""One /ws/teleop connection's logic, without the socket: messages in, replies out.

The WebSocket endpoint (api/ws_teleop.py) feeds it text and sends what it returns; tests drive
it directly with a manual clock. Motion: a ``command`` with the deadman held and a stick
deflected becomes ``rig.velocity(..., source="teleop")`` (a core request), which the servo
loop holds only for ``servo.command_timeout_s``: when commands stop coming, the watchdog
decelerates the arm. Releasing the deadman (or centring the sticks) sends an explicit stop at once.
"""

from __future__ import annotations

import math
import secrets
from typing import Any, Protocol

from rigconsole.api.auth import Role
from rigconsole.api.teleop_schema import (
    ClientMessage,
    CommandIn,
    HelloIn,
    LeaseIn,
    PingIn,
    ProtocolError,
    PtuIn,
    StopIn,
    error,
    out,
    parse,
)
from rigconsole.clock import Clock
from rigconsole.config import ConsoleConfig
from rigconsole.control.commands import Mode
from rigconsole.control.lease import ControlLease
from rigconsole.errors import Conflict, CoreUnavailable, Refused

_REFUSAL_PERIOD_S = 1.0  # repeated refusals of streamed commands: one error a second


class EventPoster(Protocol):
    def post(
        self, kind: str, message: str, *, role: str = ..., data: dict[str, Any] | None = ...
    ) -> None: ...


class TeleopRig(Protocol):
    """What a teleop session needs of the rig (rig.py's RigService; a fake in the tests)."""

    @property
    def cfg(self) -> ConsoleConfig: ...
    @property
    def lease(self) -> ControlLease: ...
    @property
    def clock(self) -> Clock: ...
    @property
    def events(self) -> EventPoster: ...
    @property
    def ptu_limits_rad(self) -> tuple[float, float, float, float]: ...
    @property
    def scan_hold(self) -> int | None: ...
    @property
    def mode(self) -> Mode: ...

    def velocity(
        self,
        mode: Mode,
        velocity: tuple[float, float, float, float, float],
        *,
        hold_s: float | None,
        source: str,
        seq: int = 0,
        frame: str = "base",
    ) -> float: ...

    def command_stop(self, source: str) -> None: ...

    def set_mode(self, mode: Mode) -> None: ...


class TeleopSession:
    def __init__(self, rig: TeleopRig, role: Role, label: str = "") -> None:
        self.rig = rig
        self.role = role
        self.client_id = secrets.token_urlsafe(12)
        self.label = label or f"{role.value}-{self.client_id[:4]}"
        self.last_seq = -1
        self.last_t_client_ms: float | None = None
        self.rtt_ms: float | None = None
        self.deadman = False
        self.streaming = False
        self.ptu_target: tuple[float, float] | None = None
        self._last_refusal_s: dict[str, float] = {}  # per message type
        self.joined = False

    # ---- lifecycle ------------------------------------------------------------------------
    def open(self) -> dict[str, Any]:
        """Join the lease (operators) and return the welcome message."""
        if self.role is Role.OPERATOR:
            self.rig.lease.join(self.client_id, self.label)
            self.joined = True
        self.rig.events.post(
            "teleop_connect",
            f"{self.label} connected",
            role=self.role.value,
            data={"client": self.label},
        )
        servo = self.rig.cfg.servo
        return out(
            "welcome",
            client_id=self.client_id,
            label=self.label,
            role=self.role.value,
            you_hold=self.rig.lease.holds(self.client_id),
            command_timeout_s=servo.command_timeout_s,
            state_rate_hz=self.rig.cfg.teleop.state_rate_hz,
            speed_levels=list(servo.speed_levels),
        )

    def close(self, reason: str = "disconnected") -> None:
        """The connection ended: a holder's motion stops at once, and the lease passes."""
        held = self.rig.lease.holds(self.client_id)
        if held or self.streaming:
            self.rig.command_stop("teleop")
        self.streaming = False
        if self.joined:
            self.rig.lease.leave(self.client_id)
        self.rig.events.post(
            "teleop_disconnect",
            f"{self.label} {reason}" + ("; arm stopped" if held else ""),
            role=self.role.value,
            data={"client": self.label, "held_lease": held},
        )

    # ---- messages -------------------------------------------------------------------------
    def handle(self, text: str | bytes) -> list[dict[str, Any]]:
        """Replies to one message. A refused message changes nothing."""
        try:
            msg = parse(text, self.rig.cfg.teleop.max_message_bytes)
            if msg.seq <= self.last_seq:
                raise ProtocolError("stale_seq", f"seq must exceed {self.last_seq}", msg.seq)
            replies = self._dispatch(msg)
        except _Quiet:
            return []
        except ProtocolError as exc:
            return [error(exc.code, exc.detail, exc.seq)]
        except Refused as exc:  # the core's arbiter: the same code as on REST
            return [error(exc.code, str(exc), msg.seq)]
        except Conflict as exc:
            return [error("conflict", str(exc), msg.seq)]
        except CoreUnavailable as exc:
            return [error("core_down", str(exc), msg.seq)]
        self.last_seq = msg.seq
        self.last_t_client_ms = msg.t_client_ms
        return replies

    def _dispatch(self, msg: ClientMessage) -> list[dict[str, Any]]:
        if isinstance(msg, PingIn):
            return self._ping(msg)
        if isinstance(msg, HelloIn):
            self.label = msg.label
            self.rig.lease.rename(self.client_id, msg.label)
            return [out("ack", seq=msg.seq, detail=f"hello {msg.label}")]
        self._require_operator(msg)
        if isinstance(msg, StopIn):
            self.rig.command_stop("teleop")
            self.streaming = False
            self.rig.events.post("stop", f"stop ({msg.reason})", role=self.role.value)
            return [out("ack", seq=msg.seq, detail="stopping")]
        if isinstance(msg, LeaseIn):
            return [out("ack", seq=msg.seq, detail=self._lease(msg))]
        self.rig.lease.touch(self.client_id)
        if not self.rig.lease.holds(self.client_id):
            if isinstance(msg, CommandIn) and not msg.deadman:
                return []  # an idle page: nothing to refuse
            self._refuse(msg, "not_holder", self._holder_text())
        if isinstance(msg, CommandIn):
            return self._command(msg)
        assert isinstance(msg, PtuIn)
        return self._ptu(msg)

    def _ping(self, msg: PingIn) -> list[dict[str, Any]]:
        if msg.rtt_ms is not None:
            self.rtt_ms = msg.rtt_ms
        if self.joined:
            self.rig.lease.touch(self.client_id)
        return [out("pong", seq=msg.seq, t_client_ms=msg.t_client_ms)]

    def _require_operator(self, msg: ClientMessage) -> None:
        if self.role is Role.OPERATOR:
            return
        if isinstance(msg, CommandIn) and not msg.deadman:
            raise _Quiet()  # a supervisor page's idle stream
        self._refuse(msg, "read_only", f"{self.role.value} connections are read-only")

    def _refuse(self, msg: ClientMessage, code: str, detail: str) -> None:
        """Refuse; streamed messages (commands, PTU targets) are refused aloud once a second,
        silently in between. Either way nothing changes."""
        if isinstance(msg, CommandIn | PtuIn):
            now = self.rig.clock.now()
            if now - self._last_refusal_s.get(msg.type, -math.inf) < _REFUSAL_PERIOD_S:
                raise _Quiet()
            self._last_refusal_s[msg.type] = now
        raise ProtocolError(code, detail, msg.seq)

    def _holder_text(self) -> str:
        holder = self.rig.lease.describe()["holder"]
        return f"the control lease is held by {holder}" if holder else "request control first"

    def _command(self, msg: CommandIn) -> list[dict[str, Any]]:
        mode = Mode(msg.mode)
        self.deadman = msg.deadman
        axes = (msg.axes[0], msg.axes[1], msg.axes[2], msg.axes[3], msg.axes[4])
        active = msg.deadman and any(a != 0.0 for a in axes)
        if active:
            try:  # the core's arbiter decides; the command also sets the mode
                self.rig.velocity(mode, axes, hold_s=None, source="teleop", seq=msg.seq,
                                  frame=msg.frame)  # fmt: skip
            except Refused as exc:
                self._refuse(msg, exc.code, str(exc))
            self.rig.lease.touch(self.client_id, motion=True)
            self.streaming = True
        else:
            if self.rig.mode is not mode:
                self.rig.set_mode(mode)
            if self.streaming:  # deadman released or sticks centred: stop now, not at timeout
                self.rig.command_stop("teleop")
                self.streaming = False
        return []

    def _ptu(self, msg: PtuIn) -> list[dict[str, Any]]:
        pmin, pmax, tmin, tmax = self.rig.ptu_limits_rad
        if not (pmin <= msg.pan_rad <= pmax and tmin <= msg.tilt_rad <= tmax):
            raise ProtocolError(
                "out_of_range",
                f"pan_rad within [{pmin:.3f}, {pmax:.3f}], "
                f"tilt_rad within [{tmin:.3f}, {tmax:.3f}]",
                msg.seq,
            )
        hold = self.rig.scan_hold  # the arbiter's hold, as the core published it
        if hold is not None:
            self._refuse(msg, "scan_running", f"scan {hold} is running: the arm and PTU are held")
        self.ptu_target = (msg.pan_rad, msg.tilt_rad)
        return []

    def _lease(self, msg: LeaseIn) -> str:
        lease = self.rig.lease
        if msg.action == "request":
            return lease.request(self.client_id)
        if msg.action == "release":
            lease.release(self.client_id)
            return "released"
        lease.answer(self.client_id, msg.action == "accept")
        return "accepted" if msg.action == "accept" else "refused"

    def teleop_state(self) -> dict[str, Any]:
        return {
            "deadman": self.deadman,
            "streaming": self.streaming,
            "rtt_ms": self.rtt_ms,
            "ack_seq": self.last_seq,
        }


class _Quiet(ProtocolError):
    """A refusal not worth a reply (the same one was just reported)."""

    def __init__(self) -> None:
        super().__init__("quiet", "")
