"""The composition root: ``create_app(settings)`` builds the rig from config in a lifespan,
starts the servo loop and the device poller, and closes everything on shutdown.
Nothing is built at import time.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

from fastapi import Depends, FastAPI, WebSocket, WebSocketDisconnect
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles

from rigconsole import __version__
from rigconsole.api import viz_proxy, ws_teleop
from rigconsole.api.auth import TokenAuth
from rigconsole.api.docs import install_docs
from rigconsole.api.errors import install_error_handlers
from rigconsole.api.gate import AuthGate, OriginPolicy, principal_of
from rigconsole.api.limits import IMPORT_PATH, BodySizeLimit, RateLimiter
from rigconsole.api.openapi import document_errors
from rigconsole.api.routes import directory as directory_routes
from rigconsole.api.routes import events as events_routes
from rigconsole.api.routes import guard, ptu, robot, state
from rigconsole.api.routes import janus as janus_routes
from rigconsole.api.routes import plans as plans_routes
from rigconsole.api.routes import recordings as recordings_routes
from rigconsole.api.routes import scans as scans_routes
from rigconsole.api.routes import session as session_routes
from rigconsole.api.routes import sim as sim_routes
from rigconsole.api.routes import video as video_routes
from rigconsole.api.sessions import SessionStore
from rigconsole.api.state import build_state
from rigconsole.api.state_hub import StateHub, TooManyClients
from rigconsole.api.strict_routes import strict_request
from rigconsole.clock import MonotonicClock
from rigconsole.config import ConsoleConfig, load_config
from rigconsole.rig import RigService
from rigconsole.services.recorder import Recorder, recordings_dir
from rigconsole.settings import Settings
from rigconsole.storage.db import Database, EventLog
from rigconsole.storage.retention import EventRetention
from rigconsole.video.service import start_video
from rigconsole.viz import start_viz

log = logging.getLogger(__name__)


def effective_config(settings: Settings) -> ConsoleConfig:
    cfg = load_config(settings.config_file)
    updates: dict[str, object] = {}
    if settings.time_scale is not None:
        updates["sim"] = cfg.sim.model_copy(update={"time_scale": settings.time_scale})
    if settings.db_path is not None:
        updates["storage"] = cfg.storage.model_copy(update={"db_path": settings.db_path})
    if settings.turn_secret:  # RIGCONSOLE_TURN_SECRET: TURN credentials (video/turn.py)
        turn = cfg.video.turn.model_copy(update={"secret": settings.turn_secret})
        updates["video"] = cfg.video.model_copy(update={"turn": turn})
    return cfg.model_copy(update=updates) if updates else cfg


def create_app(
    settings: Settings,
    *,
    config: ConsoleConfig | None = None,
    session_clock: Callable[[], float] = time.time,
) -> FastAPI:
    """``session_clock``: wall-clock seconds for session and ticket expiry (tests fake it)."""
    settings, _ = settings.with_generated_tokens()
    cfg = config or effective_config(settings)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        db = Database(cfg.storage.db_path)
        events = EventLog(db)
        # event log retention (config [storage]): now, then periodically on its own thread
        retention = EventRetention(
            events,
            max_age_s=cfg.storage.events_max_age_s,
            max_rows=cfg.storage.events_max_rows,
            period_s=cfg.storage.events_prune_period_s,
        )
        await asyncio.to_thread(retention.start)
        # starts the control core process (core/) and waits for its first state
        rig = RigService(cfg, events, MonotonicClock())
        await asyncio.to_thread(rig.start)
        app.state.rig = rig
        app.state.hub = StateHub(
            lambda: build_state(rig).model_dump_json(), cfg.teleop.state_rate_hz
        )
        # the 3D view: viser on 127.0.0.1:viser_port, reached through /viz/ (api/viz_proxy.py)
        viz = await asyncio.to_thread(
            start_viz, rig, enabled=settings.viz, port=settings.viser_port
        )
        app.state.viz = viz
        # stereo video over WebRTC (video/service.py); RIGCONSOLE_VIDEO=0 turns it off
        video = await start_video(cfg, rig.sim_scene()) if settings.video else None
        app.state.video = rig.video = video
        # the flight recorder (services/recorder.py): MCAP files in the data directory
        recorder = app.state.recorder = Recorder(
            rig, cfg.recorder, recordings_dir(cfg.recorder, cfg.storage.db_path)
        )
        await asyncio.to_thread(recorder.start)
        if video is not None:
            recorder.attach_video(video.pipeline)
        try:
            yield
        finally:
            await app.state.hub.close()
            await asyncio.to_thread(recorder.close)
            if video is not None:
                await video.close()
            if viz is not None:
                await asyncio.to_thread(viz.stop)  # type: ignore[attr-defined]
            await asyncio.to_thread(rig.close)
            retention.stop()
            events.close()
            db.close()

    app = FastAPI(
        title="rigconsole",
        version=__version__,
        description="Operator console for a remotely operated inspection arm. SI units and "
        "radians throughout; every command needs the operator token (Authorization: Bearer) "
        "or an operator session (POST /api/session).",
        lifespan=lifespan,
        docs_url=None,  # /docs: Swagger UI from vendored files (api/docs.py)
        redoc_url=None,
        # unknown query parameters are refused; a literal path's missing method is a 405
        dependencies=[Depends(strict_request)],
    )
    app.state.auth = TokenAuth(settings.operator_token, settings.supervisor_token)
    sessions = app.state.sessions = SessionStore(
        ttl_s=cfg.sessions.ttl_s,
        ticket_ttl_s=cfg.sessions.ticket_ttl_s,
        max_sessions=cfg.sessions.max_sessions,
        clock=session_clock,
    )

    def report(kind: str, message: str, data: dict[str, Any]) -> None:
        app.state.rig.events.post(kind, message, data=data)  # app.state.rig: the lifespan

    # body sizes (config/limits.toml) inside the gate: no credentials is 401 before anything,
    # a body too large is 413 before anything reads it (the last added middleware is outermost)
    app.add_middleware(
        BodySizeLimit,
        max_bytes=cfg.limits.max_body_bytes,
        per_path={IMPORT_PATH: cfg.limits.max_import_bytes},
    )
    # credentials before any body is read, secrets out of URLs, Origin checks (api/gate.py)
    app.add_middleware(
        AuthGate,
        tokens=app.state.auth,
        sessions=sessions,
        origins=OriginPolicy(cfg.sessions.allowed_origins),
        report=report,
    )
    install_docs(app)
    app.state.settings = settings
    app.state.config = cfg
    install_error_handlers(app)
    # rate limits on costly commands (config/limits.toml)
    app.state.rate_limiter = RateLimiter.from_config(cfg.limits, time.monotonic)
    plans_routes.install_plan_errors(app)  # planning refusals: reason code + details
    app.include_router(plans_routes.router, prefix="/api")
    app.include_router(session_routes.router, prefix="/api")  # login, logout, tickets
    app.include_router(recordings_routes.router, prefix="/api")  # URDF, the flight recorder
    for module in (state, robot, ptu, guard, events_routes, scans_routes, video_routes,
                   janus_routes, directory_routes):  # fmt: skip
        app.include_router(module.router, prefix="/api")
    drivers = (cfg.rig.arm.driver, cfg.rig.ptu.driver, cfg.rig.range.driver)
    if "sim" in drivers:  # the scenario API for testers exists only on the simulated rig
        app.include_router(sim_routes.router, prefix="/api")
    app.state.viz = None
    app.state.video = None
    app.include_router(viz_proxy.router)

    app.include_router(ws_teleop.router)  # /ws/teleop, /api/console/config (operator page)
    document_errors(app)  # every route's error codes with the one error body, in OpenAPI

    @app.get("/", response_class=FileResponse, include_in_schema=False)
    def index() -> FileResponse:
        """The operator console (frontend/operator.html): public, it is also the login page;
        a token after ``#token=`` is exchanged for a session cookie, then cleared."""
        return FileResponse(FRONTEND_DIR / "operator.html", headers={"Cache-Control": "no-cache"})

    # the page's ES modules, styles and the stub video module (no build step, no CDN)
    app.mount("/static", StaticFiles(directory=FRONTEND_DIR), name="static")

    @app.websocket("/ws/state")
    async def ws_state(ws: WebSocket) -> None:
        """State out at teleop.state_rate_hz (30 Hz) to any operator or supervisor (api/gate.py
        checked who): every message is a ``RigState`` (GET /api/state/schema), the same model
        as GET /api/state."""
        if principal_of(ws.scope) is None:
            await ws.close(code=4401, reason="a valid token is required")
            return
        hub: StateHub = app.state.hub
        try:
            hub.admit("state", cfg.teleop.max_state_clients)
        except TooManyClients as exc:
            await ws.close(code=4429, reason=str(exc))
            return
        try:
            await ws.accept()
            frame = 0
            while True:  # one shared frame, encoded once for every client (api/state_hub.py)
                frame, text = await hub.next_frame(frame)
                await ws.send_text(text)
        except (WebSocketDisconnect, RuntimeError):
            return
        finally:
            hub.leave("state")

    return app


FRONTEND_DIR = Path(__file__).resolve().parents[2] / "frontend"
