"""The control lease: exactly one operator connection commands the arm at a time.

Connections join with an id (unguessable, per connection) and a label (shown to everyone).
The first operator connection takes the free lease; later ones are read-only and may *request*
a takeover. The holder is told (the request is in every state message) and answers; the lease
passes without an answer when the holder disconnects, goes silent for ``lease_stale_s``, or
leaves a request unanswered for ``takeover_timeout_s`` while not driving (an operator who is
moving the arm keeps control until they agree). A holder that went stale (a frozen page) and
speaks again before anyone else took the free lease gets it back. Every change is an event.

REST callers prove they are the holder with the ``X-Client-Id`` header; with no holder at all
(nobody connected on /ws/teleop) REST operators are allowed, as before the console existed.
Time comes from an injected clock; ``poll()`` applies the timeouts and runs on every call.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from rigconsole.clock import Clock
from rigconsole.errors import Conflict
from rigconsole.operator_config import TeleopConfig

LeaseListener = Callable[[str, str, dict[str, Any]], None]


@dataclass
class _Member:
    label: str
    last_seen_s: float
    last_motion_s: float = -1e18


@dataclass
class _Request:
    client_id: str
    at_s: float


class ControlLease:
    def __init__(
        self, cfg: TeleopConfig, clock: Clock, listener: LeaseListener | None = None
    ) -> None:
        self.cfg = cfg
        self.clock = clock
        self._listener = listener
        self._lock = threading.Lock()
        self._members: dict[str, _Member] = {}
        self._holder: str | None = None
        self._since_s = 0.0
        self._request: _Request | None = None
        # a holder that went stale gets control back on its next message if nobody took it
        self._resumable: str | None = None
        self._pending: list[tuple[str, str, dict[str, Any]]] = []

    # ---- connections ----------------------------------------------------------------------
    def join(self, client_id: str, label: str) -> bool:
        """An operator connection arrives; it takes the lease if nobody holds it."""
        with self._lock:
            self._poll()
            self._members[client_id] = _Member(label, self.clock.now())
            if self._holder is None:
                self._grant(client_id, "free")
            got = self._holder == client_id
        self._flush()
        return got

    def leave(self, client_id: str) -> None:
        with self._lock:
            if client_id not in self._members:
                return
            if self._request is not None and self._request.client_id == client_id:
                self._request = None
            if self._holder == client_id:
                self._release("disconnected")
            del self._members[client_id]
        self._flush()

    def touch(self, client_id: str, *, motion: bool = False) -> None:
        """Any message from a connection keeps it fresh; ``motion``: it commanded motion."""
        with self._lock:
            m = self._members.get(client_id)
            if m is not None:
                m.last_seen_s = self.clock.now()
                if motion:
                    m.last_motion_s = m.last_seen_s
            self._poll()
            if m is not None and self._holder is None and self._resumable == client_id:
                self._grant(client_id, "resumed after going stale")
        self._flush()

    def rename(self, client_id: str, label: str) -> None:
        with self._lock:
            m = self._members.get(client_id)
            if m is not None:
                m.label = label

    # ---- takeover -------------------------------------------------------------------------
    def request(self, client_id: str) -> str:
        """Ask for control: "granted" (it was free), "pending", or "holder" (already yours)."""
        with self._lock:
            self._poll()
            if client_id not in self._members:
                raise Conflict("only an operator connection on /ws/teleop can hold control")
            if self._holder == client_id:
                return "holder"
            if self._holder is None:
                self._grant(client_id, "free")
                result = "granted"
            else:
                self._request = _Request(client_id, self.clock.now())
                self._note(
                    "lease_request",
                    f"{self._label(client_id)} asks for control",
                    {"from": self._label(client_id), "holder": self._label(self._holder)},
                )
                result = "pending"
        self._flush()
        return result

    def answer(self, client_id: str, accept: bool) -> None:
        """The holder accepts (the lease passes) or refuses a pending request."""
        with self._lock:
            self._poll()
            if self._holder != client_id:
                raise Conflict("only the lease holder can answer a takeover request")
            req = self._request
            if req is None:
                raise Conflict("there is no takeover request to answer")
            self._request = None
            if accept:
                self._grant(req.client_id, "handed over")
            else:
                self._note(
                    "lease_refused",
                    f"{self._label(client_id)} kept control",
                    {"holder": self._label(client_id), "from": self._label(req.client_id)},
                )
        self._flush()

    def release(self, client_id: str) -> None:
        """The holder gives control up voluntarily (it passes to a pending requester)."""
        with self._lock:
            if self._holder == client_id:
                self._release("released")
        self._flush()

    # ---- checks ---------------------------------------------------------------------------
    def holds(self, client_id: str | None) -> bool:
        with self._lock:
            self._poll()
            held = self._holder is not None and self._holder == client_id
        self._flush()
        return held

    def check(self, client_id: str | None) -> None:
        """Raise Conflict (409) naming the holder unless ``client_id`` may command."""
        with self._lock:
            self._poll()
            holder = self._holder
            label = self._label(holder) if holder else ""
        self._flush()
        if holder is not None and holder != client_id:
            raise Conflict(f"the control lease is held by {label}")

    def describe(self, client_id: str | None = None) -> dict[str, Any]:
        """The lease as the state shows it; ``you_hold``/``request_yours`` for one connection."""
        with self._lock:
            self._poll()
            now = self.clock.now()
            req = self._request
            out: dict[str, Any] = {
                "holder": self._label(self._holder) if self._holder else None,
                "held_for_s": now - self._since_s if self._holder else None,
                "operators": len(self._members),
                "request": None
                if req is None
                else {
                    "from": self._label(req.client_id),
                    "age_s": now - req.at_s,
                    "passes_in_s": max(0.0, self.cfg.takeover_timeout_s - (now - req.at_s)),
                },
            }
            if client_id is not None:
                out["you_hold"] = self._holder == client_id
                out["request_yours"] = req is not None and req.client_id == client_id
        self._flush()
        return out

    # ---- internals (lock held) ------------------------------------------------------------
    def _label(self, client_id: str | None) -> str:
        m = self._members.get(client_id or "")
        return m.label if m else "(gone)"

    def _grant(self, client_id: str, reason: str) -> None:
        previous = self._label(self._holder) if self._holder else None
        self._holder = client_id
        self._since_s = self.clock.now()
        self._members[client_id].last_seen_s = self._since_s
        if self._request is not None and self._request.client_id == client_id:
            self._request = None
        self._resumable = None
        label = self._label(client_id)
        self._note(
            "lease_acquired",
            f"{label} has control ({reason})",
            {"holder": label, "previous": previous, "reason": reason},
        )

    def _release(self, reason: str) -> None:
        assert self._holder is not None
        label = self._label(self._holder) if self._holder in self._members else "(gone)"
        self._resumable = self._holder if reason == "stale" else None
        self._holder = None
        self._note(
            "lease_released", f"control released ({reason})", {"previous": label, "reason": reason}
        )
        req = self._request
        if req is not None and req.client_id in self._members:
            self._request = None
            self._grant(req.client_id, f"passed: holder {reason}")

    def _poll(self) -> None:
        now = self.clock.now()
        holder = self._members.get(self._holder or "")
        if self._holder is not None and holder is None:
            self._release("gone")
            holder = self._members.get(self._holder or "")
        if holder is not None and now - holder.last_seen_s > self.cfg.lease_stale_s:
            self._release("stale")
            return
        req = self._request
        if holder is None or req is None or now - req.at_s < self.cfg.takeover_timeout_s:
            return
        if now - holder.last_motion_s < self.cfg.takeover_timeout_s:
            self._request = None
            self._note(
                "lease_refused",
                f"{holder.label} kept control (driving)",
                {
                    "holder": holder.label,
                    "from": self._label(req.client_id),
                    "reason": "holder driving",
                },
            )
        else:
            self._request = None
            self._grant(req.client_id, "takeover unanswered")

    def _note(self, kind: str, message: str, data: dict[str, Any]) -> None:
        self._pending.append((kind, message, data))

    def _flush(self) -> None:
        with self._lock:
            pending, self._pending = self._pending, []
        if self._listener is not None:
            for kind, message, data in pending:
                self._listener(kind, message, data)
