"""Dependency aliases: the rig service, the caller's role, operator-only routes."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Header, HTTPException, Query, Request, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from rigconsole.api.auth import Role, TokenAuth
from rigconsole.rig import RigService

_bearer = HTTPBearer(auto_error=False, description="operator or supervisor token")


def get_rig(request: Request) -> RigService:
    rig: RigService = request.app.state.rig
    return rig


def get_auth(request: Request) -> TokenAuth:
    auth: TokenAuth = request.app.state.auth
    return auth


def caller_role(
    auth: Annotated[TokenAuth, Depends(get_auth)],
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
    token: Annotated[str | None, Query(description="token, for links and WebSockets")] = None,
) -> Role:
    supplied = credentials.credentials if credentials is not None else token
    if not supplied:
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            "a token is required: Authorization: Bearer <token> or ?token=",
            headers={"WWW-Authenticate": "Bearer"},
        )
    role = auth.role_for(supplied)
    if role is None:
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED, "unknown token", headers={"WWW-Authenticate": "Bearer"}
        )
    return role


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
ReaderDep = Annotated[Role, Depends(caller_role)]
OperatorDep = Annotated[Role, Depends(operator_role)]
AnyOperatorDep = Annotated[Role, Depends(any_operator)]
