"""Login sessions: a page exchanges its token once for an HttpOnly cookie; tickets for
WebSockets; logout; operators list and revoke sessions (api/sessions.py holds them)."""

from __future__ import annotations

import logging
from datetime import UTC, datetime
from typing import Annotated, Literal

from fastapi import APIRouter, Body, Depends, Request, Response, status
from fastapi.responses import JSONResponse
from fastapi.security import HTTPAuthorizationCredentials
from pydantic import BaseModel, ConfigDict, Field

from rigconsole.api.auth import Role, TokenAuth
from rigconsole.api.deps import AnyOperatorDep, CallerDep, SessionsDep, bearer_scheme, get_auth
from rigconsole.api.gate import principal_of
from rigconsole.api.sessions import COOKIE, Session
from rigconsole.rig import RigService

log = logging.getLogger(__name__)
router = APIRouter(tags=["session"])
Via = Literal["bearer", "session", "ticket"]
_UNAUTHORIZED = {"description": "no valid token", "content": {"application/json": {}}}


class LoginRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    token: Annotated[str, Field(min_length=1, max_length=512, strict=True)] | None = Field(
        None, description="operator or supervisor token (or send it as Authorization: Bearer)"
    )


class SessionOut(BaseModel):
    """The caller's session. ``id`` is public (listings, revocation), not the secret."""

    role: Role
    via: Via
    id: str | None = Field(None, description="the session id (null for a Bearer token)")
    expires_at: datetime | None = Field(None, description="when the session ends (UTC)")
    expires_in_s: float | None = Field(None, description="seconds until it ends")


class SessionInfo(BaseModel):
    id: str
    role: Role
    created_at: datetime
    last_seen_at: datetime
    expires_at: datetime
    client: str = Field(description="the client address at login")


class SessionList(BaseModel):
    sessions: list[SessionInfo]


class TicketOut(BaseModel):
    ticket: str = Field(description="single use: wss://host/ws/...?ticket=<ticket>")
    expires_in_s: float


def _utc(t_unix_s: float) -> datetime:
    return datetime.fromtimestamp(t_unix_s, UTC)


def _client(request: Request) -> str:
    return f"{request.client.host}:{request.client.port}" if request.client else "?"


def _events_post(request: Request, kind: str, message: str, role: str, **data: str) -> None:
    rig: RigService = request.app.state.rig
    rig.events.post(kind, message, role=role, data=data)


@router.post(
    "/session",
    response_model=SessionOut,
    responses={401: _UNAUTHORIZED},
    summary="Log in: exchange a token for a session cookie",
)
def login(
    request: Request,
    response: Response,
    sessions: SessionsDep,
    auth: Annotated[TokenAuth, Depends(get_auth)],
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer_scheme)],
    body: Annotated[LoginRequest | None, Body()] = None,
) -> SessionOut | JSONResponse:
    """The token in the body (``{"token": ...}``) or as ``Authorization: Bearer``. Sets an
    HttpOnly, SameSite=Strict cookie (Secure over TLS) that expires with the session."""
    token = body.token if body is not None and body.token else None
    if token is None and credentials is not None:
        token = credentials.credentials
    role = auth.role_for(token)
    if role is None:
        _events_post(request, "login_failed", "login refused", "none", client=_client(request))
        return JSONResponse(
            {"error": "unauthorized", "detail": "unknown token"},
            status_code=status.HTTP_401_UNAUTHORIZED,
            headers={"WWW-Authenticate": "Bearer"},
        )
    # always a new secret (no fixation); an older session of this browser stays valid for the
    # tabs still using it until it expires or is revoked
    session, secret = sessions.create(role, _client(request))
    response.set_cookie(
        COOKIE,
        secret,
        max_age=int(sessions.ttl_s),
        path="/",
        httponly=True,
        samesite="strict",
        secure=request.url.scheme == "https",
    )
    _events_post(
        request, "login", f"{role} logged in", role, session=session.id, client=session.client
    )
    return _out(session, "session", sessions.ttl_s)


def _out(session: Session, via: Via, left_s: float) -> SessionOut:
    return SessionOut(
        role=session.role,
        via=via,
        id=session.id,
        expires_at=_utc(session.expires_unix_s),
        expires_in_s=round(left_s, 1),
    )


@router.get("/session", response_model=SessionOut, summary="Who am I (and until when)")
def current(principal: CallerDep, sessions: SessionsDep) -> SessionOut:
    session = sessions.get(principal.session_id) if principal.session_id else None
    if session is not None:
        return _out(session, principal.via, session.expires_unix_s - sessions.now())
    return SessionOut(role=principal.role, via=principal.via)


@router.delete(
    "/session", status_code=status.HTTP_204_NO_CONTENT, summary="Log out (ends this session)"
)
def logout(request: Request, response: Response, sessions: SessionsDep) -> Response:
    """Ends the session of the presented cookie, if any, and clears the cookie. Its open
    WebSockets close at their next message."""
    principal = principal_of(request.scope)
    if principal is not None and principal.session_id is not None:
        sessions.revoke(principal.session_id)
        _events_post(
            request, "logout", f"{principal.role} logged out", principal.role,
            session=principal.session_id,
        )  # fmt: skip
    out = Response(status_code=status.HTTP_204_NO_CONTENT)
    out.delete_cookie(COOKIE, path="/", httponly=True, samesite="strict")
    return out


@router.post(
    "/session/ticket",
    response_model=TicketOut,
    summary="A single-use WebSocket ticket (for clients that cannot send the cookie)",
)
def ticket(principal: CallerDep, sessions: SessionsDep) -> TicketOut:
    value = sessions.issue_ticket(principal.role, principal.session_id)
    return TicketOut(ticket=value, expires_in_s=sessions.ticket_ttl_s)


@router.get("/sessions", response_model=SessionList, summary="Live sessions (operator)")
def list_sessions(_role: AnyOperatorDep, sessions: SessionsDep) -> SessionList:
    """Every live session: id, role, created, last seen, expiry, client. Never the secret."""
    return SessionList(
        sessions=[
            SessionInfo(
                id=s.id,
                role=s.role,
                created_at=_utc(s.created_unix_s),
                last_seen_at=_utc(s.last_seen_unix_s),
                expires_at=_utc(s.expires_unix_s),
                client=s.client,
            )
            for s in sessions.list()
        ]
    )


@router.delete(
    "/sessions/{session_id}",
    status_code=status.HTTP_204_NO_CONTENT,
    responses={404: {"description": "no such session"}},
    summary="Revoke a session (operator)",
)
def revoke(
    request: Request, session_id: str, role: AnyOperatorDep, sessions: SessionsDep
) -> Response:
    """Ends it now; its open WebSockets close (4401) at their next message."""
    ended = sessions.revoke(session_id[:64])
    if ended is None:
        detail = f"no session {session_id[:64]!r}"
        return JSONResponse({"error": "not_found", "detail": detail}, status_code=404)
    log.info("session %s (%s) revoked by an operator", ended.id, ended.role)
    _events_post(
        request, "session_revoked", f"{ended.role} session {ended.id} revoked", role,
        session=ended.id, client=ended.client,
    )  # fmt: skip
    return Response(status_code=status.HTTP_204_NO_CONTENT)
