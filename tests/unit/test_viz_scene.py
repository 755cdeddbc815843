"""The 3D view's scene: capsule geometry and poses, cloud precision, plans, read-only filter."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator

import msgspec
import numpy as np
import pytest
import viser

from rigconsole.api.viz_proxy import allowed_upstream
from rigconsole.collision import CapsuleModel, point_segment_distance
from rigconsole.config import load_config
from rigconsole.control.guard import GuardReport, GuardStatus
from rigconsole.kinematics.arm import ArmKinematics
from rigconsole.viz.geometry import (
    capsule_mesh,
    cloud_frame,
    matrix_from_wxyz,
    segment_from_pose,
    wxyz_from_matrix,
)
from rigconsole.viz.layers import PlanLayer, densify
from rigconsole.viz.scene import COLOR_SLOWING, COLOR_STOPPED, ArmScene, CapsuleStates

CFG = load_config()
KIN = ArmKinematics(CFG.arm)
CAPS = CapsuleModel(CFG.arm, KIN)


@pytest.fixture(scope="module")
def server() -> Iterator[viser.ViserServer]:
    srv = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield srv
    srv.stop()


def _random_q(rng: np.random.Generator) -> np.ndarray:
    lo = np.array([j.min_rad for j in CFG.arm.joints])
    hi = np.array([j.max_rad for j in CFG.arm.joints])
    return rng.uniform(lo, hi)


def test_capsule_mesh_lies_on_the_capsule_surface() -> None:
    radius, length = 0.05, 0.2
    verts, faces = capsule_mesh(radius, length)
    a, b = np.array([0, 0, -length / 2]), np.array([0, 0, length / 2])
    d = point_segment_distance(verts.astype(np.float64), a, b)
    np.testing.assert_allclose(d, radius, atol=1e-6)
    assert faces.max() < len(verts) and faces.dtype == np.uint32


def test_quaternions_round_trip_rotations() -> None:
    rng = np.random.default_rng(3)
    for _ in range(50):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        R = q * np.sign(np.linalg.det(q))
        np.testing.assert_allclose(matrix_from_wxyz(wxyz_from_matrix(R)), R, atol=1e-9)


def _pose(handle: object) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = matrix_from_wxyz(np.asarray(handle.wxyz))  # type: ignore[attr-defined]
    T[:3, 3] = handle.position  # type: ignore[attr-defined]
    return T


def test_capsule_poses_in_scene_match_guard_segments_for_random_configurations(
    server: viser.ViserServer,
) -> None:
    scene = ArmScene(server, CFG, KIN, CAPS)
    rng = np.random.default_rng(7)
    for _ in range(25):
        q = _random_q(rng)
        assert scene.update_arm(q)
        p0, p1 = CAPS.segments(q)  # the guard's geometry
        for i, name in enumerate(CAPS.names):
            link = server.scene.get_handle_by_name(f"/arm/link{CAPS.link[i]}")
            capsule = server.scene.get_handle_by_name(f"/arm/link{CAPS.link[i]}/{name}")
            assert link is not None and capsule is not None
            T_base_capsule = _pose(link) @ _pose(capsule)  # the scene tree composes these
            s0, s1 = segment_from_pose(
                T_base_capsule[:3, 3], wxyz_from_matrix(T_base_capsule[:3, :3]), scene.lengths_m[i]
            )
            np.testing.assert_allclose(s0, p0[i], atol=1e-6)
            np.testing.assert_allclose(s1, p1[i], atol=1e-6)


def test_unchanged_joints_send_no_arm_update(server: viser.ViserServer) -> None:
    scene = ArmScene(server, CFG, KIN, CAPS)
    q = np.array(CFG.arm.named_poses["scan"])
    assert scene.update_arm(q)
    assert not scene.update_arm(q + 1e-7)


def test_capsules_coloured_by_clearance_state(server: viser.ViserServer) -> None:
    scene = ArmScene(server, CFG, KIN, CAPS)
    scene.update_arm(np.zeros(5))
    clearance = np.full(CAPS.n_capsules, np.inf)
    i_stop, i_slow = CAPS.index("wrist"), CAPS.index("forearm_a")
    clearance[i_stop], clearance[i_slow] = 0.01, 0.05
    scene.update_guard(None, CapsuleStates(clearance, margin_m=0.03, slow_down_m=0.06))
    assert scene.capsule_handles[i_stop].color == COLOR_STOPPED
    assert scene.capsule_handles[i_slow].color == COLOR_SLOWING


def test_cloud_keeps_millimetre_precision() -> None:
    rng = np.random.default_rng(1)
    for extent_m in (0.3, 1.5, 6.0):
        pts = rng.uniform(-extent_m, extent_m, (5000, 3)) + np.array([0.6, -0.2, 0.4])
        centre, rel, precision = cloud_frame(pts)
        back = rel.astype(np.float64) + centre
        assert np.max(np.abs(back - pts)) < 0.0005
        assert precision == ("float16" if extent_m < 1.0 else "float32")


def test_plan_shows_ghost_arms_and_tcp_path_then_clears(server: viser.ViserServer) -> None:
    layer = PlanLayer(server, KIN, CAPS)
    home = np.array(CFG.arm.named_poses["home"])
    scan = np.array(CFG.arm.named_poses["scan"])
    layer.show(np.stack([home, (home + scan) / 2, scan]))
    path = server.scene.get_handle_by_name("/plan/tcp_path")
    assert path is not None
    np.testing.assert_allclose(path.points[-1, 1], KIN.tcp_m(scan), atol=1e-5)
    assert server.scene.get_handle_by_name("/plan/ghost_2/wrist") is not None
    layer.clear()
    assert server.scene.get_handle_by_name("/plan/tcp_path") is None
    assert server.scene.get_handle_by_name("/plan/ghost_2/wrist") is None


def test_plan_refuses_bad_waypoints(server: viser.ViserServer) -> None:
    layer = PlanLayer(server, KIN, CAPS)
    for bad in (np.zeros((3, 4)), np.zeros((0, 5)), np.full((2, 5), np.nan)):
        with pytest.raises(ValueError):
            layer.show(bad)


def test_densified_path_passes_through_waypoints() -> None:
    q = np.array([[0, 0, 0, 0, 0], [0.5, 0, 0, 0, 0], [0.5, -0.3, 0.2, 0, 0]], dtype=float)
    dense = densify(q, step_rad=0.05)
    for w in q:
        assert np.min(np.max(np.abs(dense - w), axis=1)) < 1e-12
    assert np.max(np.abs(np.diff(dense, axis=0))) <= 0.05 + 1e-12


def _msg(kind: str, **fields: object) -> bytes:
    return msgspec.msgpack.encode({"type": kind, **fields})


def test_read_only_filter_forwards_only_camera_and_view_controls() -> None:
    views = frozenset({"view-1"})
    camera = _msg("ViewerCameraMessage", wxyz=[1, 0, 0, 0], position=[1, 1, 1], fov=1.0)
    assert allowed_upstream(camera, views) == "ViewerCameraMessage"
    assert allowed_upstream(_msg("GuiUpdateMessage", uuid="view-1", updates={"value": True}), views)
    for blocked in (
        _msg("GuiUpdateMessage", uuid="a-button", updates={"value": 1}),
        _msg("GuiUpdateMessage", uuid="view-1", updates={"disabled": False}),
        _msg("SceneNodeClickMessage", name="/arm"),
        _msg("TransformControlsUpdateMessage", name="/x"),
        _msg("FileTransferStartUpload", transfer_uuid="u"),
        b"\xff\x00not msgpack",
    ):
        assert allowed_upstream(blocked, views) is None


def _report(**kw: object) -> GuardReport:
    base: dict[str, object] = dict(
        status=GuardStatus.SLOWING, clearance_m=0.05, margin_m=0.035, stopping_distance_m=0.01,
        slow_down_m=0.06, speed_scale=0.5, closest_capsule="wrist", closest_point_m=None,
        obstacle="point", other_capsule=None, override=False, override_expires_in_s=None,
        override_by=None, no_map=False, map_points=100, map_id="m", map_age_s=1.0, stops=0,
        reason="near an obstacle",
    )  # fmt: skip
    base.update(kw)
    for f in dataclasses.fields(GuardReport):  # fields the guard adds later: a neutral value
        base.setdefault(f.name, base["margin_m"] if f.name.endswith("_m") else 0)
    return GuardReport(**base)  # type: ignore[arg-type]


def test_guard_explained_closest_point_line_and_margin_shell(server: viser.ViserServer) -> None:
    scene = ArmScene(server, CFG, KIN, CAPS)
    q = np.array(CFG.arm.named_poses["scan"])
    scene.update_arm(q)
    i = CAPS.index("wrist")
    p0, p1 = CAPS.segments(q)
    axis = p1[i] - p0[i]
    normal = np.cross(axis, [0.3, -0.2, 1.0])
    normal /= np.linalg.norm(normal)  # perpendicular to the axis at the midpoint
    point = (p0[i] + p1[i]) / 2 + normal * (CAPS.radius_m[i] + 0.05)
    scene.update_guard(_report(closest_point_m=tuple(point)), None)
    marker = server.scene.get_handle_by_name("/guard/closest_point")
    assert marker is not None and marker.visible
    np.testing.assert_allclose(marker.position, point, atol=1e-9)
    line = server.scene.get_handle_by_name("/guard/closest_line")
    assert line is not None and line.visible
    gap = np.linalg.norm(line.points[0, 1] - line.points[0, 0])
    assert abs(gap - 0.05) < 1e-4  # from the capsule's surface to the point: the clearance
    shell = server.scene.get_handle_by_name(f"/arm/link{CAPS.link[i]}/wrist/margin_shell")
    assert shell is not None and shell.visible
    shell_r = np.max(np.linalg.norm(shell.vertices[:, :2], axis=1))
    assert abs(shell_r - (CAPS.radius_m[i] + 0.036)) < 1e-3  # radius + margin (2 mm steps)
    scene.update_guard(_report(clearance_m=None, closest_point_m=None), None)
    assert not marker.visible and not shell.visible
