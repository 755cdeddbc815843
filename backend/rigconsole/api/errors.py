"""Map the console's typed errors to HTTP: one error body for every status.

Every error answer is ``{"error": <code>, "detail": <text>, ...}`` (:class:`ErrorBody`): 422 bad
values (also ``field``: which one), 409 state conflicts, 401/403 auth, 404 unknown ids, 405,
413 too large, 429 rate limited, 503 devices. The server never answers 500 to a client's
mistake; a bug answers 500 with the same body, and no traceback.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from http import HTTPStatus

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from rigconsole.api.schemas import ErrorBody, ValidationErrorBody, ValidationIssue
from rigconsole.api.strict_routes import allow_header, route_table
from rigconsole.errors import BadRequest, Conflict, CoreUnavailable, Refused
from rigconsole.hardware.errors import DeviceError, NotReady
from rigconsole.kinematics.arm import IKError

log = logging.getLogger(__name__)

# the error code of each status raised as an HTTPException (deps.py, routes, middleware)
STATUS_CODES: dict[int, str] = {
    400: "bad_request",
    401: "unauthorized",
    403: "forbidden",
    404: "not_found",
    405: "method_not_allowed",
    409: "conflict",
    413: "too_large",
    415: "unsupported_media_type",
    422: "invalid_request",
    429: "rate_limited",
    503: "unavailable",
}


def error_code(status_code: int) -> str:
    if status_code in STATUS_CODES:
        return STATUS_CODES[status_code]
    try:
        return HTTPStatus(status_code).phrase.lower().replace(" ", "_").replace("-", "_")
    except ValueError:
        return "error"


def error_response(
    status_code: int,
    error: str,
    detail: str,
    *,
    headers: Mapping[str, str] | None = None,
    **extra: object,
) -> JSONResponse:
    body = ErrorBody(error=error, detail=detail, **extra)
    return JSONResponse(body.model_dump(), status_code=status_code, headers=headers)


def validation_body(exc: RequestValidationError) -> ValidationErrorBody:
    """Which field and why; the offending input is not echoed (it may be NaN or huge)."""
    issues = [
        ValidationIssue(
            loc=[str(p) for p in err.get("loc", ())],
            msg=str(err.get("msg", "")),
            type=str(err.get("type", "")),
        )
        for err in exc.errors()
    ]
    first = issues[0] if issues else ValidationIssue(loc=[], msg="invalid request", type="")
    # loc is ("body" | "query" | "path" | "header", name, ...): the field is the rest
    field = ".".join(first.loc[1:]) or (first.loc[0] if first.loc else None)
    detail = f"{field}: {first.msg}" if field else first.msg
    return ValidationErrorBody(
        error="invalid_request", detail=detail, field=field, errors=issues[:20]
    )


def install_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(RequestValidationError)
    async def _invalid(_: Request, exc: RequestValidationError) -> JSONResponse:
        return JSONResponse(validation_body(exc).model_dump(), status_code=422)

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        detail = exc.detail if isinstance(exc.detail, str) else str(exc.detail)
        if exc.status_code == 400:  # FastAPI: a body it could not decode is bad input: 422
            return error_response(422, "invalid_request", f"body: {detail}", field="body")
        headers = dict(exc.headers or {})
        if exc.status_code == 405:  # exactly the methods of the resource asked for
            headers.update(allow_header(route_table(request.app).allowed(request.url.path)))
        return error_response(
            exc.status_code, error_code(exc.status_code), detail, headers=headers or None
        )

    @app.exception_handler(BadRequest)
    async def _bad(_: Request, exc: BadRequest) -> JSONResponse:
        return error_response(422, "bad_request", str(exc), field=exc.field)

    @app.exception_handler(IKError)
    async def _ik(_: Request, exc: IKError) -> JSONResponse:
        return error_response(422, "unreachable", str(exc))

    @app.exception_handler(Refused)
    async def _refused(_: Request, exc: Refused) -> JSONResponse:
        # the motion arbiter's typed reason (core/arbiter.py), the same code as on /ws/teleop
        return error_response(409, exc.code, str(exc))

    @app.exception_handler(CoreUnavailable)
    async def _core_down(_: Request, exc: CoreUnavailable) -> JSONResponse:
        return error_response(503, "core_down", str(exc))

    @app.exception_handler(Conflict)
    async def _conflict(_: Request, exc: Conflict) -> JSONResponse:
        return error_response(409, "conflict", str(exc))

    @app.exception_handler(NotReady)
    async def _not_ready(_: Request, exc: NotReady) -> JSONResponse:
        return error_response(409, "not_ready", str(exc))

    @app.exception_handler(DeviceError)
    async def _device(_: Request, exc: DeviceError) -> JSONResponse:
        fault = getattr(exc, "fault", None)  # ArmFault: emergency, impact, position_error, ...
        extra = {"fault": fault} if fault else {}
        return error_response(503, "device_fault", str(exc), device=exc.device, **extra)

    @app.exception_handler(Exception)
    async def _bug(request: Request, exc: Exception) -> JSONResponse:
        log.error("unhandled error on %s %s", request.method, request.url.path, exc_info=exc)
        return error_response(500, "internal_error", "internal error (logged)")
