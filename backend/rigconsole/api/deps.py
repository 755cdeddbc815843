"""Dependency aliases: the rig service, the caller's role, operator-only routes.

Credentials are checked before the body is read, by the ASGI middleware in api/gate.py; these
dependencies read the :class:`Principal` it found (and refuse if there is none: fail closed).
The security schemes here only describe the credentials in OpenAPI."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Header, HTTPException, Request, status
from fastapi.security import APIKeyCookie, HTTPAuthorizationCredentials, HTTPBearer

from rigconsole.api.auth import Principal, Role, TokenAuth
from rigconsole.api.gate import principal_of
from rigconsole.api.sessions import COOKIE, SessionStore
from rigconsole.rig import RigService

bearer_scheme = HTTPBearer(auto_error=False, description="operator or supervisor token")
cookie_scheme = APIKeyCookie(
    name=COOKIE, auto_error=False, description="session from POST /api/session (pages)"
)


def get_rig(request: Request) -> RigService:
    rig: RigService = request.app.state.rig
    return rig


def get_auth(request: Request) -> TokenAuth:
    auth: TokenAuth = request.app.state.auth
    return auth


def get_sessions(request: Request) -> SessionStore:
    sessions: SessionStore = request.app.state.sessions
    return sessions


def caller(
    request: Request,
    _credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer_scheme)],
    _session: Annotated[str | None, Depends(cookie_scheme)],
) -> Principal:
    principal = principal_of(request.scope)
    if principal is None:  # the gate lets only public routes through without one
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            "credentials are required: Authorization: Bearer <token> or a session",
            headers={"WWW-Authenticate": "Bearer"},
        )
    return principal


def caller_role(principal: Annotated[Principal, Depends(caller)]) -> Role:
    return principal.role


def any_operator(role: Annotated[Role, Depends(caller_role)]) -> Role:
    """An operator token, whoever holds the control lease (for stop: anyone may stop)."""
    if role is not Role.OPERATOR:
        raise HTTPException(status.HTTP_403_FORBIDDEN, f"{role} tokens are read-only")
    return role


def operator_role(
    request: Request,
    role: Annotated[Role, Depends(any_operator)],
    client_id: Annotated[
        str | None,
        Header(alias="X-Client-Id", description="the /ws/teleop connection id of the page"),
    ] = None,
) -> Role:
    """An operator token that may command now: 409 naming the holder when another connection
    holds the control lease (control/lease.py). With no holder, REST operators may command."""
    rig: RigService = request.app.state.rig
    rig.lease.check(client_id)
    return role


RigDep = Annotated[RigService, Depends(get_rig)]
CallerDep = Annotated[Principal, Depends(caller)]
SessionsDep = Annotated[SessionStore, Depends(get_sessions)]
ReaderDep = Annotated[Role, Depends(caller_role)]
OperatorDep = Annotated[Role, Depends(operator_role)]
AnyOperatorDep = Annotated[Role, Depends(any_operator)]
