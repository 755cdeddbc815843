"""The 3D view in the running console: scene nodes after start-up, a map, a scan and a plan
(through viser's server-side scene API), the credential checks, the read-only WebSocket proxy."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Any

import httpx
import msgspec
import numpy as np
import pytest
import websockets
from fastapi.testclient import TestClient

from rigconsole.app import create_app
from rigconsole.viz import NullViz
from support.app import OPERATOR, SUPERVISOR, console, settings, wait_for
from support.browser import live_server

PTU = "/arm/link3/ptu"
STARTUP_NODES = [
    "/floor", "/base_frame", "/arm/skeleton", "/arm/link1", "/arm/link5", PTU, f"{PTU}/body",
    f"{PTU}/cam_left", f"{PTU}/cam_right", f"{PTU}/rays", "/guard/closest_point",
    "/guard/closest_line", "/truth/wall", "/truth/pipe",
]  # fmt: skip


def _node(viz: Any, name: str) -> Any:
    return viz.server.scene.get_handle_by_name(name)


def test_scene_holds_arm_ptu_guard_and_truth_nodes_after_startup(tmp_path: Path) -> None:
    with console(tmp_path) as client:
        rig, viz = client.app.state.rig, client.app.state.viz  # type: ignore[attr-defined]
        assert rig.viz is viz
        caps = rig.capsules
        capsules = [f"/arm/link{k}/{n}" for k, n in zip(caps.link, caps.names, strict=True)]
        for name in STARTUP_NODES + capsules:
            assert _node(viz, name) is not None, name
        assert not _node(viz, "/truth/wall").visible  # toggled on from the view's GUI
        assert _node(viz, "/map/cloud") is None  # no map yet


def test_map_cloud_appears_when_the_world_is_rebuilt(tmp_path: Path) -> None:
    with console(tmp_path) as client:
        rig, viz = client.app.state.rig, client.app.state.viz  # type: ignore[attr-defined]
        pts = np.random.default_rng(0).uniform([0.5, -0.5, 0.0], [0.7, 0.5, 0.8], (4000, 3))
        world = rig.world.rebuild(pts, map_id="test")
        wait_for(lambda: _node(viz, "/map/cloud") is not None, timeout_s=5)
        cloud = _node(viz, "/map/cloud")
        assert cloud.points.shape == (4000, 3)
        sent = cloud.points.astype(np.float64) + np.asarray(cloud.position)
        assert np.max(np.abs(sent - world.points_m)) < 0.0005  # sub-millimetre after float16
        assert len(np.unique(cloud.colors, axis=0)) > 10  # coloured by height


class FakeScanner:
    """Stands in for the scan service: a running scan with some points so far."""

    def __init__(self, points_m: np.ndarray) -> None:
        self.active: int | None = 7
        self.progress: float | None = 0.4
        self.points = points_m

    def live_points_m(self) -> np.ndarray:
        return self.points

    def state(self) -> dict[str, Any]:
        return {"id": 7, "kind": "main", "status": "running", "progress": 0.4,
                "point_count": len(self.points)}  # fmt: skip

    def close(self) -> None:
        return None


def test_scan_points_and_progress_appear_while_a_scan_runs(tmp_path: Path) -> None:
    with console(tmp_path) as client:
        rig, viz = client.app.state.rig, client.app.state.viz  # type: ignore[attr-defined]
        real = getattr(rig, "scanner", None)
        pts = np.random.default_rng(1).uniform(0.3, 0.6, (250, 3))
        rig.scanner = FakeScanner(pts)
        try:
            wait_for(lambda: _node(viz, "/scan/points") is not None, timeout_s=5)
            assert _node(viz, "/scan/points").points.shape == (250, 3)
            wait_for(lambda: "40%" in viz.scan_text.value, timeout_s=5)
            assert viz.scan_bar.visible
        finally:
            if real is not None:
                rig.scanner = real


def test_plan_shows_through_rig_viz_and_clears(tmp_path: Path) -> None:
    with console(tmp_path) as client:
        rig, viz = client.app.state.rig, client.app.state.viz  # type: ignore[attr-defined]
        home = np.array(rig.cfg.arm.named_poses["home"])
        scan = np.array(rig.cfg.arm.named_poses["scan"])
        rig.viz.show_plan(np.stack([home, scan]))
        assert _node(viz, "/plan/tcp_path") is not None
        assert _node(viz, "/plan/ghost_1/wrist") is not None
        rig.viz.clear_plan()
        assert _node(viz, "/plan/tcp_path") is None


def test_viz_page_refuses_without_credentials_and_serves_operator_and_supervisor(
    tmp_path: Path,
) -> None:
    with console(tmp_path) as client:
        assert client.get("/viz/").status_code == 401
        assert client.get(f"/viz/?token={SUPERVISOR}").status_code == 401  # never in a URL
        for token in (SUPERVISOR, OPERATOR):
            r = client.get("/viz/", headers={"Authorization": f"Bearer {token}"})
            assert r.status_code == 200 and "<title>Viser</title>" in r.text
        assert client.post("/api/session", json={"token": SUPERVISOR}).status_code == 200
        assert client.get("/viz/").status_code == 200  # the page's session cookie
        redirect = client.get("/viz?hideViserLogo", follow_redirects=False)
        assert redirect.status_code == 307 and redirect.headers["location"].startswith("/viz/?")


def test_viz_off_leaves_a_no_op_plan_view(tmp_path: Path) -> None:
    app = create_app(settings(tmp_path).model_copy(update={"viz": False}))
    with TestClient(app) as client:
        rig = client.app.state.rig  # type: ignore[attr-defined]
        assert isinstance(rig.viz, NullViz)
        rig.viz.show_plan(np.zeros((2, 5)))
        assert (
            client.get("/viz/", headers={"Authorization": f"Bearer {SUPERVISOR}"}).status_code
            == 503
        )


def _camera_message() -> bytes:
    return msgspec.msgpack.encode({
        "type": "ViewerCameraMessage", "wxyz": [1.0, 0.0, 0.0, 0.0], "position": [1.0, 1.0, 1.0],
        "fov": 1.0, "near": 0.01, "far": 100.0, "image_height": 480, "image_width": 640,
        "look_at": [0.0, 0.0, 0.0], "up_direction": [0.0, 0.0, 1.0],
    })  # fmt: skip


async def _probe(ws_url: str, **kw: Any) -> tuple[int, bytes | None]:
    """Connect, read the first window, send a camera and a forbidden GUI click."""
    async with websockets.connect(ws_url, subprotocols=["viser-v1.1.1"], max_size=None, **kw) as ws:  # type: ignore[list-item]  # fmt: skip
        first = await asyncio.wait_for(ws.recv(), timeout=10)
        await ws.send(_camera_message())
        click = {"type": "GuiUpdateMessage", "uuid": "e-stop", "updates": {"value": True}}
        await ws.send(msgspec.msgpack.encode(click))
        await asyncio.sleep(0.3)
        return 0, first if isinstance(first, bytes) else None


@pytest.mark.timeout(60)
def test_viz_socket_needs_a_session_or_token_and_forwards_only_camera_messages(
    tmp_path: Path,
) -> None:
    with live_server(settings(tmp_path)) as (base, app):
        ws_base = base.replace("http", "ws") + "/viz"
        with pytest.raises(websockets.InvalidStatus):
            asyncio.run(_probe(ws_base))
        with pytest.raises(websockets.InvalidStatus):  # a token in the URL is not accepted
            asyncio.run(_probe(f"{ws_base}?token={SUPERVISOR}"))
        login = httpx.post(f"{base}/api/session", json={"token": SUPERVISOR})
        cookie = {"Cookie": f"rigconsole_session={login.cookies['rigconsole_session']}"}
        with pytest.raises(websockets.InvalidStatus):  # the session cookie from another site
            asyncio.run(_probe(ws_base, origin="http://evil.example", additional_headers=cookie))
        asyncio.run(_probe(ws_base, origin=base, additional_headers=cookie))  # the page itself
        bearer = {"Authorization": f"Bearer {SUPERVISOR}"}
        _, first = asyncio.run(_probe(ws_base, additional_headers=bearer))
        assert first is not None and len(first) > 1000  # the scene replay
        viz = app.state.viz
        wait_for(lambda: viz.proxy_dropped.get("GuiUpdateMessage") == 2, timeout_s=5)
        assert set(viz.proxy_dropped) == {"GuiUpdateMessage"}
