"""Who is calling: two roles (operators command, supervisors read) and how they proved it.

Programs send a long-lived token as ``Authorization: Bearer <token>``; pages exchange it once
for a session cookie (api/sessions.py); a WebSocket client that cannot send the cookie uses a
single-use ticket. A token in a URL's query is never accepted (URLs end up in logs).
"""

from __future__ import annotations

import hmac
from dataclasses import dataclass
from enum import StrEnum
from typing import Literal


class Role(StrEnum):
    OPERATOR = "operator"
    SUPERVISOR = "supervisor"


@dataclass(frozen=True)
class Principal:
    """An authenticated caller: the role, how it was proved, and the session if there is one."""

    role: Role
    via: Literal["bearer", "session", "ticket"]
    session_id: str | None = None


class TokenAuth:
    def __init__(self, operator_token: str, supervisor_token: str) -> None:
        if not operator_token or not supervisor_token:
            raise ValueError("both tokens are required")
        self._tokens = ((operator_token, Role.OPERATOR), (supervisor_token, Role.SUPERVISOR))

    def role_for(self, token: str | None) -> Role | None:
        if not token:
            return None
        found: Role | None = None
        for known, role in self._tokens:
            # compare every token, constant time, so timing does not reveal which matched
            if hmac.compare_digest(known.encode(), token.encode("utf-8", "surrogatepass")):
                found = role
        return found


def bearer_token(authorization: str | None) -> str | None:
    """The token of an ``Authorization: Bearer <token>`` header, else None."""
    if not authorization:
        return None
    scheme, _, value = authorization.partition(" ")
    if scheme.lower() == "bearer" and value.strip():
        return value.strip()
    return None
