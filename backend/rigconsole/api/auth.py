"""Bearer-token auth with two roles: operators command, supervisors read.

A token comes as ``Authorization: Bearer <token>`` or ``?token=`` (for WebSocket and page URLs).
"""

from __future__ import annotations

import hmac
from enum import StrEnum


class Role(StrEnum):
    OPERATOR = "operator"
    SUPERVISOR = "supervisor"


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
            if hmac.compare_digest(known.encode(), token.encode()):
                found = role
        return found


def token_from(authorization: str | None, query_token: str | None) -> str | None:
    if authorization:
        scheme, _, value = authorization.partition(" ")
        if scheme.lower() == "bearer" and value.strip():
            return value.strip()
        return None
    return query_token or None
