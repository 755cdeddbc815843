"""The viser scene of the rig: floor and base frame, the arm as its capsule collision model,
the kinematic skeleton, the PTU with its camera frustums and IR rays, and the guard explained.

:class:`ArmScene` owns the scene nodes and updates them from plain values (joints, PTU
angles, a guard report); it reads nothing by itself, so tests drive it directly. Updates send
only what changed. Node names (the tree viewers and tests see):

- ``/floor``, ``/base_frame``
- ``/arm/link<k>``: DH frame k (0 = base .. 5 = tool), posed by forward kinematics; only these
  five moving frames are re-sent as the arm moves (cheap: ten small messages per update)
- ``/arm/link<k>/<capsule name>``: one mesh per configured capsule, fixed in its link frame at
  its axis segment's midpoint with local +z along the segment, so the composed pose is exactly
  ``CapsuleModel.segments`` (the guard's geometry)
- ``/arm/skeleton``: line segments through the DH frame origins
- ``/arm/link3/ptu`` (the head frame), ``.../ptu/body``, ``.../ptu/cam_left``,
  ``.../ptu/cam_right``, ``.../ptu/rays``
- ``/guard/closest_point``, ``/guard/closest_line``; the margin shell as
  ``/arm/link<k>/<capsule>/margin_shell`` on the closest capsule while near
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import viser

from rigconsole.collision import CapsuleModel
from rigconsole.config import ConsoleConfig
from rigconsole.control.guard import GuardReport, GuardStatus
from rigconsole.kinematics.arm import ArmKinematics
from rigconsole.kinematics.head import pose_link3_head
from rigconsole.viz.geometry import F64, capsule_mesh, segment_poses, wxyz_from_matrix

# capsule colours by clearance state (RGB)
COLOR_CLEAR = (150, 165, 185)
COLOR_SLOWING = (240, 170, 40)
COLOR_STOPPED = (225, 50, 40)
COLOR_FIXED = (105, 110, 120)  # capsules not checked against the world (base, turret)
COLOR_SHELL = (240, 120, 60)
# joints that moved less than this since the last update are not re-sent (radians)
_Q_EPS_RAD = 1e-5
# the margin shell is rebuilt when the required margin changes by more than this (metres)
_SHELL_STEP_M = 0.002
# camera image aspect (width / height) of the stereo cameras as configured for video
_CAMERA_ASPECT = 4.0 / 3.0
N_FRAMES = 6  # DH frames 0 (base) .. 5 (tool)
PTU = "/arm/link3/ptu"  # the PTU rides on the forearm (DH frame 3)


@dataclass(frozen=True)
class CapsuleStates:
    """Per-capsule clearance state for colouring: clearance_m (C,), inf beyond the horizon."""

    clearance_m: F64
    margin_m: float
    slow_down_m: float


class ArmScene:
    """Scene nodes for the arm, PTU and guard. Call from one thread (the viz thread)."""

    def __init__(
        self,
        server: viser.ViserServer,
        cfg: ConsoleConfig,
        kin: ArmKinematics,
        capsules: CapsuleModel,
    ) -> None:
        self.server = server
        self.cfg = cfg
        self.kin = kin
        self.capsules = capsules
        self.lengths_m = np.linalg.norm(capsules.p1_link_m - capsules.p0_link_m, axis=1)
        self._q: F64 | None = None
        self._ptu: tuple[float, float] | None = None
        self._colors: list[tuple[int, int, int]] = []
        self._shell_key: tuple[int, float] | None = None
        self._guard_key: tuple[object, ...] | None = None
        self._build_static()
        self._build_arm()
        self._build_ptu()
        self._build_guard()

    # ---- building --------------------------------------------------------------------------
    def _build_static(self) -> None:
        scene = self.server.scene
        scene.set_up_direction("+z")
        scene.add_grid(
            "/floor",
            width=2.0,
            height=2.0,
            cell_size=0.1,
            section_size=0.5,
            plane="xy",
            position=(0.0, 0.0, self.cfg.guard.floor_z_m or 0.0),
        )
        scene.add_frame("/base_frame", axes_length=0.12, axes_radius=0.004)

    def _build_arm(self) -> None:
        scene = self.server.scene
        caps = self.capsules
        self.link_handles = [
            scene.add_frame(f"/arm/link{k}", show_axes=False) for k in range(N_FRAMES)
        ]
        self.capsule_handles = []
        self.capsule_names = []
        pos, wxyz = segment_poses(caps.p0_link_m, caps.p1_link_m)  # in each capsule's link
        for i, name in enumerate(caps.names):
            verts, faces = capsule_mesh(float(caps.radius_m[i]), float(self.lengths_m[i]))
            color = COLOR_CLEAR if caps.world_mask[i] else COLOR_FIXED
            self._colors.append(color)
            node = f"/arm/link{int(caps.link[i])}/{name}"
            handle = scene.add_mesh_simple(
                node, verts, faces, color=color, opacity=0.9, position=pos[i], wxyz=wxyz[i]
            )
            self.capsule_handles.append(handle)
            self.capsule_names.append(node)
        self._capsule_local = (pos, wxyz)
        self.skeleton = scene.add_line_segments(
            "/arm/skeleton",
            np.zeros((N_FRAMES - 1, 2, 3), np.float32),
            (30, 30, 30),
            thickness=0.006,
        )

    def _build_ptu(self) -> None:
        scene = self.server.scene
        cams = self.cfg.rig.cameras
        self.ptu = scene.add_frame(PTU, show_axes=True, axes_length=0.05, axes_radius=0.003)
        scene.add_box(f"{PTU}/body", color=(60, 60, 70), dimensions=(0.05, 0.09, 0.05))
        hfov = math.radians(cams.hfov_deg)
        vfov = 2 * math.atan(math.tan(hfov / 2) / _CAMERA_ASPECT)
        # viser frustums look along their local +z with +y down (OpenCV): x = right = -y_head,
        # y = down = -z_head, z = forward = +x_head
        head2cam = np.column_stack([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
        wxyz = wxyz_from_matrix(head2cam)
        for side, y_m in (("left", cams.baseline_m / 2), ("right", -cams.baseline_m / 2)):
            scene.add_camera_frustum(
                f"{PTU}/cam_{side}",
                fov=vfov,
                aspect=_CAMERA_ASPECT,
                scale=0.06,
                thickness=0.002,
                color=(40, 120, 220),
                wxyz=wxyz,
                position=(0.03, y_m, 0.0),
            )
        n = len(self.cfg.rig.range.sensors)
        self.rays = scene.add_line_segments(
            f"{PTU}/rays", np.zeros((max(n, 1), 2, 3), np.float32), (230, 40, 200), thickness=0.003
        )

    def _build_guard(self) -> None:
        scene = self.server.scene
        self.closest_point = scene.add_icosphere(
            "/guard/closest_point", radius=0.008, color=COLOR_STOPPED, visible=False
        )
        self.closest_line = scene.add_line_segments(
            "/guard/closest_line",
            np.zeros((1, 2, 3), np.float32),
            COLOR_STOPPED,
            thickness=0.003,
            visible=False,
        )
        self.shell: viser.MeshHandle | None = None  # on the closest capsule, when near

    # ---- updates ---------------------------------------------------------------------------
    def update_arm(self, q_rad: F64, *, force: bool = False) -> bool:
        """Pose the moving link frames and the skeleton at q (5,); False if q has not changed."""
        q = np.asarray(q_rad, dtype=np.float64)
        if not force and self._q is not None and np.max(np.abs(q - self._q)) < _Q_EPS_RAD:
            return False
        self._q = q.copy()
        T_base_frame = self.kin.frames(q)
        for k in range(1, N_FRAMES):
            self.link_handles[k].position = T_base_frame[k, :3, 3]
            self.link_handles[k].wxyz = wxyz_from_matrix(T_base_frame[k, :3, :3])
        origins = T_base_frame[:, :3, 3]
        self.skeleton.points = np.stack([origins[:-1], origins[1:]], axis=1).astype(np.float32)
        return True

    def update_ptu(self, pan_rad: float, tilt_rad: float, ranges_m: list[float]) -> None:
        """Pose the PTU head frame on the forearm and draw the IR rays (NaN: to max range)."""
        key = (round(pan_rad, 5), round(tilt_rad, 5))
        if self._ptu != key:
            self._ptu = key
            T = pose_link3_head(pan_rad, tilt_rad, self.cfg.arm.ptu_mount)
            self.ptu.position = T[:3, 3]
            self.ptu.wxyz = wxyz_from_matrix(T[:3, :3])
        segs = []
        for sensor, d in zip(self.cfg.rig.range.sensors, ranges_m, strict=False):
            start = np.asarray(sensor.offset_head_m, dtype=np.float64)
            length = d if math.isfinite(d) else sensor.max_range_m
            segs.append([start, start + np.array([length, 0.0, 0.0])])
        if segs:
            pts = np.asarray(segs, dtype=np.float32)
            if not np.array_equal(pts, self.rays.points):
                self.rays.points = pts

    def update_guard(self, report: GuardReport | None, states: CapsuleStates | None) -> None:
        """Colour the capsules by clearance; mark the closest point; the shell when near."""
        if states is not None:
            self._color_capsules(report, states)
        near = (
            report is not None
            and report.clearance_m is not None
            and report.closest_point_m is not None
            and report.closest_capsule is not None
        )
        key: tuple[object, ...] = (
            (report.closest_capsule, report.closest_point_m, report.margin_m, self._q_key())
            if near and report is not None
            else (None,)
        )
        if key == self._guard_key:
            return
        self._guard_key = key
        if not near or report is None or report.closest_point_m is None:
            self.closest_point.visible = False
            self.closest_line.visible = False
            if self.shell is not None:
                self.shell.visible = False
            return
        self._mark_closest(report)

    def _q_key(self) -> tuple[float, ...]:
        return () if self._q is None else tuple(np.round(self._q, 4))

    def _color_capsules(self, report: GuardReport | None, states: CapsuleStates) -> None:
        stopped = report is not None and report.status is GuardStatus.STOPPED
        no_map = report is not None and report.no_map  # nothing known: red, never "clear"
        closest = report.closest_capsule if report is not None else None
        for i, handle in enumerate(self.capsule_handles):
            c = float(states.clearance_m[i])
            if not self.capsules.world_mask[i]:
                color = COLOR_FIXED
            elif no_map or c < states.margin_m or (stopped and closest == self.capsules.names[i]):
                color = COLOR_STOPPED
            elif c < states.margin_m + states.slow_down_m:
                color = COLOR_SLOWING
            else:
                color = COLOR_CLEAR
            if self._colors[i] != color:
                self._colors[i] = color
                handle.color = color

    def _mark_closest(self, report: GuardReport) -> None:
        assert report.closest_point_m is not None and report.closest_capsule is not None
        i = self.capsules.index(report.closest_capsule)
        point = np.asarray(report.closest_point_m, dtype=np.float64)
        q = self._q if self._q is not None else np.zeros(5)
        p0, p1 = self.capsules.segments(q)
        a, b = p0[i], p1[i]
        ab = b - a
        t = float(np.clip(np.dot(point - a, ab) / max(float(np.dot(ab, ab)), 1e-18), 0.0, 1.0))
        axis_pt = a + t * ab
        gap = point - axis_pt
        dist = float(np.linalg.norm(gap))
        surface = axis_pt + gap * (float(self.capsules.radius_m[i]) / dist) if dist > 0 else axis_pt
        self.closest_point.position = point
        self.closest_point.visible = True
        self.closest_line.points = np.asarray([[surface, point]], dtype=np.float32)
        self.closest_line.visible = True
        self._place_shell(i, report.margin_m)

    def _place_shell(self, i: int, margin_m: float) -> None:
        """The required margin as a translucent shell around capsule i (in its own frame)."""
        step = round(margin_m / _SHELL_STEP_M) * _SHELL_STEP_M
        if self._shell_key != (i, step) or self.shell is None:
            self._shell_key = (i, step)
            if self.shell is not None:
                self.shell.remove()
            radius = float(self.capsules.radius_m[i]) + step
            verts, faces = capsule_mesh(radius, float(self.lengths_m[i]))
            self.shell = self.server.scene.add_mesh_simple(
                f"{self.capsule_names[i]}/margin_shell",
                verts,
                faces,
                color=COLOR_SHELL,
                opacity=0.18,
            )
        self.shell.visible = True

    def set_skeleton_visible(self, visible: bool) -> None:
        self.skeleton.visible = visible
