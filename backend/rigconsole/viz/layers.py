"""Scene layers that change rarely: the active map's cloud, a scan's live points, a planned
path (ghost arms and the TCP's path) and, in simulation, the world's true geometry.

Node names: ``/map/cloud``; ``/scan/points``; ``/plan/ghost_<k>/<capsule>``,
``/plan/tcp_path``; ``/truth/<primitive name>``.
"""

from __future__ import annotations

import itertools
import math
from typing import Literal

import numpy as np
import viser

from rigconsole.collision import CapsuleModel
from rigconsole.config import WorldConfig
from rigconsole.kinematics.arm import ArmKinematics
from rigconsole.viz.geometry import (
    F64,
    capsule_mesh,
    cloud_frame,
    distance_to_capsules,
    ramp_colors,
    segment_poses,
    wxyz_from_matrix,
    z_to,
)

CloudColoring = Literal["height", "distance"]
POINT_SIZE_M = 0.006
# distance colouring: red at contact, blue at this distance from the arm and beyond
DISTANCE_RANGE_M = 0.5
# joint-space spacing of the samples along a planned path (radians, the largest joint)
_PLAN_STEP_RAD = 0.02
# at most this many ghost arms along a plan (the last is the goal)
MAX_GHOSTS = 4
GHOST_COLOR = (60, 200, 230)


class CloudLayer:
    """The active map's point cloud, centred so float16 keeps sub-millimetre steps."""

    def __init__(self, server: viser.ViserServer) -> None:
        self.server = server
        self.points_m: F64 = np.zeros((0, 3))
        self.version: int | None = None
        self.coloring: CloudColoring = "height"
        self.handle: viser.PointCloudHandle | None = None

    def colors(self, segments: tuple[F64, F64, F64] | None) -> np.ndarray:
        pts = self.points_m
        if self.coloring == "distance" and segments is not None:
            d = distance_to_capsules(pts, *segments)
            return ramp_colors(DISTANCE_RANGE_M - d, 0.0, DISTANCE_RANGE_M)
        z = pts[:, 2] if len(pts) else np.zeros(0)
        lo, hi = (float(z.min()), float(z.max())) if len(z) else (0.0, 1.0)
        return ramp_colors(z, lo, max(hi, lo + 1e-3))

    def set_points(
        self, points_m: F64, version: int, segments: tuple[F64, F64, F64] | None
    ) -> None:
        """Replace the cloud (N, 3) in the base frame; an empty cloud removes the node."""
        self.points_m = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
        if len(self.points_m) == 0:
            if self.handle is not None:
                self.handle.remove()
                self.handle = None
            self.version = version
            return
        centre, rel, precision = cloud_frame(self.points_m)
        self.handle = self.server.scene.add_point_cloud(
            "/map/cloud",
            rel,
            self.colors(segments),
            point_size=POINT_SIZE_M,
            precision=precision,  # type: ignore[arg-type]
            position=centre,
            point_shading="flat",
        )
        self.version = version  # after the add: the cloud is in viser's buffer now

    def recolor(self, segments: tuple[F64, F64, F64] | None) -> None:
        if self.handle is not None:
            self.handle.colors = self.colors(segments)


class ScanLayer:
    """The points of a running scan as they are measured (kept until the map changes)."""

    def __init__(self, server: viser.ViserServer) -> None:
        self.server = server
        self.points_m: list[F64] = []
        self.handle: viser.PointCloudHandle | None = None
        self.scan_id: object = None
        self.sent = 0

    def start(self, scan_id: object) -> None:
        self.clear()
        self.scan_id = scan_id

    def add(self, points_m: F64) -> None:
        pts = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        if len(pts):
            self.points_m.append(pts)

    def replace(self, points_m: F64) -> None:
        self.points_m = [np.asarray(points_m, dtype=np.float64).reshape(-1, 3)]

    @property
    def count(self) -> int:
        return sum(len(p) for p in self.points_m)

    def flush(self) -> None:
        """Send the points if there are new ones (call at a paced rate)."""
        if self.count == self.sent or self.count == 0:
            return
        pts = np.concatenate(self.points_m)
        self.points_m = [pts]
        self.handle = self.server.scene.add_point_cloud(
            "/scan/points",
            pts.astype(np.float32),
            (255, 40, 200),
            point_size=1.6 * POINT_SIZE_M,
            precision="float32",
            point_shading="flat",
        )
        self.sent = len(pts)

    def clear(self) -> None:
        self.points_m, self.sent, self.scan_id = [], 0, None
        if self.handle is not None:
            self.handle.remove()
            self.handle = None


class PlanLayer:
    """A planned path before it runs: ghost arms along it and the TCP's path."""

    def __init__(self, server: viser.ViserServer, kin: ArmKinematics, caps: CapsuleModel) -> None:
        self.server = server
        self.kin = kin
        self.caps = caps
        self.lengths_m = np.linalg.norm(caps.p1_link_m - caps.p0_link_m, axis=1)
        self.handles: list[viser.SceneNodeHandle] = []
        self.waypoints_rad: F64 | None = None

    def show(self, q_waypoints_rad: F64) -> None:
        q = np.asarray(q_waypoints_rad, dtype=np.float64)
        if q.ndim != 2 or q.shape[1] != 5 or len(q) == 0 or not np.all(np.isfinite(q)):
            raise ValueError("q_waypoints_rad must be a finite (K, 5) array with K >= 1")
        self.clear()
        self.waypoints_rad = q
        dense = densify(q)
        tcp = self.kin.tcp_m(dense)
        scene = self.server.scene
        if len(tcp) >= 2:
            segs = np.stack([tcp[:-1], tcp[1:]], axis=1).astype(np.float32)
            self.handles.append(
                scene.add_line_segments("/plan/tcp_path", segs, GHOST_COLOR, thickness=0.004)
            )
        picks = np.unique(np.linspace(0, len(q) - 1, min(MAX_GHOSTS, len(q))).round().astype(int))
        for k, idx in enumerate(picks):
            goal = idx == len(q) - 1
            self._ghost(k, q[idx], opacity=0.45 if goal else 0.2)

    def _ghost(self, k: int, q: F64, opacity: float) -> None:
        p0, p1 = self.caps.segments(q)
        pos, wxyz = segment_poses(p0, p1)
        for i, name in enumerate(self.caps.names):
            verts, faces = capsule_mesh(
                float(self.caps.radius_m[i]), float(self.lengths_m[i]), around=12, rings=3
            )
            self.handles.append(
                self.server.scene.add_mesh_simple(
                    f"/plan/ghost_{k}/{name}",
                    verts,
                    faces,
                    color=GHOST_COLOR,
                    opacity=opacity,
                    position=pos[i],
                    wxyz=wxyz[i],
                )
            )

    def clear(self) -> None:
        for handle in self.handles:
            handle.remove()
        self.handles = []
        self.waypoints_rad = None


def densify(q_waypoints_rad: F64, step_rad: float = _PLAN_STEP_RAD) -> F64:
    """Straight joint-space segments between waypoints, sampled every ``step_rad``: (M, 5)."""
    q = np.asarray(q_waypoints_rad, dtype=np.float64)
    out = [q[:1]]
    for a, b in itertools.pairwise(q):
        n = max(1, math.ceil(float(np.max(np.abs(b - a))) / step_rad))
        t = np.arange(1, n + 1)[:, None] / n
        out.append(a + (b - a) * t)
    return np.concatenate(out)


def add_truth(server: viser.ViserServer, world: WorldConfig) -> list[viser.SceneNodeHandle]:
    """The simulated world's primitives as translucent solids under ``/truth`` (hidden)."""
    scene = server.scene
    color, alpha = (120, 200, 120), 0.3
    handles: list[viser.SceneNodeHandle] = []
    for p in world.primitives:
        name = f"/truth/{p.name}"
        if p.kind == "plane":
            R = z_to(np.asarray(p.normal))
            h: viser.SceneNodeHandle = scene.add_box(
                name,
                color=color,
                dimensions=(2.0, 2.0, 0.002),
                opacity=alpha,
                position=p.centre_m,
                wxyz=wxyz_from_matrix(R),
                visible=False,
            )
        elif p.kind == "box":
            c, s = math.cos(p.yaw_rad), math.sin(p.yaw_rad)
            R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            h = scene.add_box(
                name,
                color=color,
                dimensions=np.asarray(p.half_extents_m) * 2.0,
                opacity=alpha,
                position=p.centre_m,
                wxyz=wxyz_from_matrix(R),
                visible=False,
            )
        elif p.kind == "cylinder":
            h = scene.add_cylinder(
                name,
                radius=p.radius_m,
                height=2 * p.half_length_m,
                color=color,
                opacity=alpha,
                position=p.centre_m,
                wxyz=wxyz_from_matrix(z_to(np.asarray(p.axis))),
                visible=False,
            )
        else:
            h = scene.add_icosphere(
                name,
                radius=p.radius_m,
                color=color,
                opacity=alpha,
                position=p.centre_m,
                visible=False,
            )
        handles.append(h)
    return handles
