"""Errors of the console's own rules (not device faults). The API maps them to status codes."""

from __future__ import annotations


class Conflict(RuntimeError):
    """The request conflicts with the rig's state (not homed, busy, lease held): HTTP 409."""


class BadRequest(ValueError):
    """The request is well-formed but its values are refused (e.g. out of limits): HTTP 422."""

    def __init__(self, message: str, *, field: str | None = None) -> None:
        super().__init__(message)
        self.field = field


class Refused(Conflict):
    """The motion arbiter (core/arbiter.py) refuses a request now, for a typed reason: HTTP 409
    with ``error`` = :attr:`code` on REST, the same code on /ws/teleop."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code


class CoreUnavailable(RuntimeError):
    """The control core process is not running (died, restarting) or did not answer: HTTP 503."""
