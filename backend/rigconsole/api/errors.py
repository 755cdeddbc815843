"""Map the console's typed errors to HTTP: 422 bad values, 409 state conflicts, 503 devices.
The server never answers 500 to a client's mistake."""

from __future__ import annotations

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from rigconsole.errors import BadRequest, Conflict, CoreUnavailable, Refused
from rigconsole.hardware.errors import DeviceError, NotReady
from rigconsole.kinematics.arm import IKError


def _body(error: str, detail: str, **extra: object) -> dict[str, object]:
    return {"error": error, "detail": detail, **extra}


def _validation_detail(exc: RequestValidationError) -> list[dict[str, object]]:
    """Which field and why; the offending input is not echoed (it may be NaN or huge)."""
    return [
        {
            "loc": [str(p) for p in err.get("loc", ())],
            "msg": str(err.get("msg", "")),
            "type": str(err.get("type", "")),
        }
        for err in exc.errors()
    ]


def install_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(RequestValidationError)
    async def _invalid(_: Request, exc: RequestValidationError) -> JSONResponse:
        detail = _validation_detail(exc)
        first = detail[0] if detail else {"loc": [], "msg": "invalid request"}
        field = ".".join(str(p) for p in first["loc"][1:]) or None  # type: ignore[index]
        return JSONResponse(
            {"error": "invalid_request", "detail": detail, "field": field}, status_code=422
        )

    @app.exception_handler(BadRequest)
    async def _bad(_: Request, exc: BadRequest) -> JSONResponse:
        return JSONResponse(_body("bad_request", str(exc), field=exc.field), status_code=422)

    @app.exception_handler(IKError)
    async def _ik(_: Request, exc: IKError) -> JSONResponse:
        return JSONResponse(_body("unreachable", str(exc)), status_code=422)

    @app.exception_handler(Refused)
    async def _refused(_: Request, exc: Refused) -> JSONResponse:
        # the motion arbiter's typed reason (core/arbiter.py), the same code as on /ws/teleop
        return JSONResponse(_body(exc.code, str(exc)), status_code=409)

    @app.exception_handler(CoreUnavailable)
    async def _core_down(_: Request, exc: CoreUnavailable) -> JSONResponse:
        return JSONResponse(_body("core_down", str(exc)), status_code=503)

    @app.exception_handler(Conflict)
    async def _conflict(_: Request, exc: Conflict) -> JSONResponse:
        return JSONResponse(_body("conflict", str(exc)), status_code=409)

    @app.exception_handler(NotReady)
    async def _not_ready(_: Request, exc: NotReady) -> JSONResponse:
        return JSONResponse(_body("not_ready", str(exc)), status_code=409)

    @app.exception_handler(DeviceError)
    async def _device(_: Request, exc: DeviceError) -> JSONResponse:
        return JSONResponse(_body("device_fault", str(exc), device=exc.device), status_code=503)
