"""The composition root: ``create_app(settings)`` builds the rig from config in a lifespan,
starts the servo loop and the device poller, and closes everything on shutdown.
Nothing is built at import time.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import Depends, FastAPI, WebSocket, WebSocketDisconnect
from fastapi.responses import FileResponse, HTMLResponse
from fastapi.staticfiles import StaticFiles

from rigconsole import __version__
from rigconsole.api import ws_teleop
from rigconsole.api.auth import TokenAuth, token_from
from rigconsole.api.errors import install_error_handlers
from rigconsole.api.limits import IMPORT_PATH, BodySizeLimit, RateLimiter
from rigconsole.api.openapi import document_errors
from rigconsole.api.routes import events as events_routes
from rigconsole.api.routes import guard, ptu, robot, state
from rigconsole.api.routes import plans as plans_routes
from rigconsole.api.routes import scans as scans_routes
from rigconsole.api.routes import video as video_routes
from rigconsole.api.state import build_state
from rigconsole.api.strict_routes import strict_request
from rigconsole.clock import Clock, MonotonicClock, ScaledClock
from rigconsole.config import ConsoleConfig, load_config
from rigconsole.hardware.registry import build_devices
from rigconsole.rig import RigService
from rigconsole.settings import Settings
from rigconsole.storage.db import Database, EventLog
from rigconsole.storage.retention import EventRetention
from rigconsole.video.service import start_video
from rigconsole.viz import proxy as viz_proxy
from rigconsole.viz import start_viz

log = logging.getLogger(__name__)
STATE_STREAM_HZ = 30.0


def effective_config(settings: Settings) -> ConsoleConfig:
    cfg = load_config(settings.config_file)
    updates: dict[str, object] = {}
    if settings.time_scale is not None:
        updates["sim"] = cfg.sim.model_copy(update={"time_scale": settings.time_scale})
    if settings.db_path is not None:
        updates["storage"] = cfg.storage.model_copy(update={"db_path": settings.db_path})
    return cfg.model_copy(update=updates) if updates else cfg


def make_sim_clock(cfg: ConsoleConfig) -> Clock:
    """The simulated devices' clock (homing, PTU motion, sensor timing), possibly faster than
    real time. The servo loop always runs in real time: people and gamepads do."""
    scale = cfg.sim.time_scale
    return MonotonicClock() if scale == 1.0 else ScaledClock(scale)


def create_app(settings: Settings, *, config: ConsoleConfig | None = None) -> FastAPI:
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
        devices = build_devices(cfg, make_sim_clock(cfg))
        rig = RigService(cfg, devices, MonotonicClock(), events)
        await asyncio.to_thread(rig.start)
        app.state.rig = rig
        # the 3D view: viser on 127.0.0.1:viser_port, reached through /viz/ (viz/proxy.py)
        viz = await asyncio.to_thread(
            start_viz, rig, enabled=settings.viz, port=settings.viser_port
        )
        app.state.viz = viz
        # stereo video over WebRTC (video/service.py); RIGCONSOLE_VIDEO=0 turns it off
        video = await start_video(cfg, devices) if settings.video else None
        app.state.video = rig.video = video
        try:
            yield
        finally:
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
        "radians throughout; every command needs the operator token.",
        lifespan=lifespan,
        # unknown query parameters are refused; a literal path's missing method is a 405
        dependencies=[Depends(strict_request)],
    )
    app.state.auth = TokenAuth(settings.operator_token, settings.supervisor_token)
    app.state.settings = settings
    app.state.config = cfg
    install_error_handlers(app)
    # limits (config/limits.toml): body sizes before anything reads a body; costly commands
    app.state.rate_limiter = RateLimiter.from_config(cfg.limits, time.monotonic)
    app.add_middleware(
        BodySizeLimit,
        max_bytes=cfg.limits.max_body_bytes,
        per_path={IMPORT_PATH: cfg.limits.max_import_bytes},
    )
    plans_routes.install_plan_errors(app)  # planning refusals: reason code + details
    app.include_router(plans_routes.router, prefix="/api")
    for module in (state, robot, ptu, guard, events_routes, scans_routes, video_routes):
        app.include_router(module.router, prefix="/api")
    app.state.viz = None
    app.state.video = None
    app.include_router(viz_proxy.router)

    app.include_router(ws_teleop.router)  # /ws/teleop, /api/console/config (operator page)
    document_errors(app)  # every route's error codes with the one error body, in OpenAPI

    @app.get("/", response_class=FileResponse, include_in_schema=False)
    def index() -> FileResponse:
        """The operator console (frontend/operator.html; token in ?token= or a login field)."""
        return FileResponse(FRONTEND_DIR / "operator.html", headers={"Cache-Control": "no-cache"})

    @app.get("/state-view", response_class=HTMLResponse, include_in_schema=False)
    def state_view() -> str:
        return _INDEX_HTML

    # the page's ES modules, styles and the stub video module (no build step, no CDN)
    app.mount("/static", StaticFiles(directory=FRONTEND_DIR), name="static")

    @app.websocket("/ws/state")
    async def ws_state(ws: WebSocket) -> None:
        """State out at 30 Hz to any valid token (operator or supervisor): every message is
        a ``RigState`` (GET /api/state/schema), the same model as GET /api/state."""
        token = token_from(ws.headers.get("authorization"), ws.query_params.get("token"))
        if app.state.auth.role_for(token) is None:
            await ws.close(code=4401, reason="a valid token is required")
            return
        await ws.accept()
        try:
            while True:
                # a worker thread: device locks (the sim arm's integration) never stall the loop
                state = await asyncio.to_thread(build_state, app.state.rig)
                await ws.send_json(state.model_dump(mode="json"))
                await asyncio.sleep(1.0 / STATE_STREAM_HZ)
        except (WebSocketDisconnect, RuntimeError):
            return

    return app


FRONTEND_DIR = Path(__file__).resolve().parents[2] / "frontend"
_INDEX_HTML = (FRONTEND_DIR / "index.html").read_text(encoding="utf-8")
