"""Typed planning refusals. Each says why, in words and as data; the API maps them to 422/409."""

from __future__ import annotations

from typing import Any

from rigconsole.errors import BadRequest, Conflict


class PlanRefused(BadRequest):
    """A goal the planner will not plan to (HTTP 422). ``reason`` is a stable code."""

    def __init__(
        self,
        reason: str,
        message: str,
        *,
        field: str | None = None,
        details: dict[str, Any] | None = None,
    ) -> None:
        super().__init__(message, field=field)
        self.reason = reason
        self.details = details or {}


class PlanConflict(Conflict):
    """The rig's state does not allow this plan (HTTP 409): stale plan, arm in contact, ..."""

    def __init__(self, reason: str, message: str, details: dict[str, Any] | None = None) -> None:
        super().__init__(message)
        self.reason = reason
        self.details = details or {}
