"""The simulated stereo pair on the PTU head: renders the simulated world and the arm from the
head's current pose (kinematics/head.py ``T_base_head``), cheaply enough to leave the servo loop
its CPU.

How it stays cheap: the static world is ray cast (``SimWorld.raycast``) at a small size
(``sim_render_width_px``, 128 px wide by default: about 7 ms per eye) and scaled up, only when
the head has moved, at most ``sim_render_max_rate_hz``, and on a renderer thread of its own, so
frames keep their rate while the head moves (the background then lags the head by at most one
rendering). The moving arm is drawn over that background every frame as projected capsules (a
few ``cv2.line`` calls). Floor and walls carry a 10 cm checker so the stereo pair has texture
to fuse.

Camera frames: the head frame is x forward, y left, z up; each camera looks along +x from
``CAMERA_OFFSET_HEAD_M`` +- half the baseline along y. Pixel (u, v) sees the head-frame ray
(f, cx - u, cy - v) with f = (W / 2) / tan(hfov / 2).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable

import cv2
import numpy as np
from numpy.typing import NDArray

from rigconsole.collision import CapsuleModel
from rigconsole.hardware.cameras import no_signal_frame
from rigconsole.hardware.protocols import StereoFrame
from rigconsole.niceness import lower_priority
from rigconsole.sim.world import SimWorld

F64 = NDArray[np.float64]
U8 = NDArray[np.uint8]

# the cameras sit just above the PTU's rotation centre, a little forward (head frame, metres)
CAMERA_OFFSET_HEAD_M = (0.02, 0.0, 0.035)
MAX_RANGE_M = 8.0
CHECKER_M = 0.10
NEAR_M = 0.03
# BGR colours per primitive kind, the sky, and the arm's links (by DH frame)
KIND_BGR = {
    "plane": (150, 150, 140),
    "box": (150, 190, 215),
    "cylinder": (40, 120, 230),
    "sphere": (170, 120, 90),
}
SKY_BGR = np.array([120.0, 90.0, 60.0])
LINK_BGR = [
    (90, 90, 90),
    (40, 170, 240),
    (60, 200, 250),
    (80, 220, 255),
    (200, 200, 200),
    (230, 230, 230),
]

HeadPose = Callable[[], tuple[F64, F64]]  # () -> (T_base_head (4, 4), arm q_rad (5,))


class CameraFaults:
    """Simulation: injected camera faults (services/scenario.py). ``lost``: both cameras
    deliver "NO SIGNAL" frames, as a real pair does when its USB link is gone."""

    def __init__(self) -> None:
        self.lost = False


def _eye_dirs_head(width_px: int, height_px: int, hfov_rad: float) -> F64:
    """Unit ray directions (H*W, 3) in the head frame for a pinhole camera looking along +x."""
    f = (width_px / 2) / math.tan(hfov_rad / 2)
    u = np.arange(width_px) + 0.5 - width_px / 2
    v = np.arange(height_px) + 0.5 - height_px / 2
    uu, vv = np.meshgrid(u, v)
    dirs = np.stack([np.full_like(uu, f), -uu, -vv], axis=-1).reshape(-1, 3)
    result: F64 = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    return result


def _carries_camera(a: F64, b: F64, radius_m: float) -> bool:
    """True when the camera (the origin) is inside or touching this capsule (a..b, camera
    coordinates): the part the cameras are mounted on, not something they see."""
    ab = b - a
    s = float(np.clip(-a @ ab / max(float(ab @ ab), 1e-12), 0.0, 1.0))
    return float(np.linalg.norm(a + s * ab)) < radius_m + 0.01


class SimStereoCamera:
    def __init__(
        self,
        world: SimWorld,
        capsules: CapsuleModel,
        head_pose: HeadPose,
        *,
        baseline_m: float,
        hfov_deg: float,
        rate_hz: float,
        render_width_px: int = 128,
        render_max_rate_hz: float = 10.0,
        faults: CameraFaults | None = None,
    ) -> None:
        self.world = world
        self.faults = faults or CameraFaults()
        self.capsules = capsules
        self.head_pose = head_pose
        self.baseline_m = baseline_m
        self.hfov_rad = math.radians(hfov_deg)
        self.period_s = 1.0 / rate_hz
        self.render_width_px = render_width_px
        self.render_min_period_s = 1.0 / render_max_rate_hz
        self._colours_version = -1
        self._prim_bgr, self._is_plane = self._colours()
        self._dirs: dict[tuple[int, int], F64] = {}
        self._last_read = time.monotonic()
        # the background: the newest rendering (size, (left, right)) and the pose it shows
        self._latest: tuple[tuple[int, int], tuple[U8, U8]] | None = None
        self._rendered_pose: F64 | None = None
        self._rendered_t = -math.inf
        self._rendered_version = -1
        self._wanted: tuple[F64, tuple[int, int]] | None = None
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._renderer: threading.Thread | None = None
        self.background_renders = 0

    # ---- public ------------------------------------------------------------------------------
    def read(self, width_px: int, height_px: int) -> StereoFrame:
        # a simulated camera delivers at its frame rate: wait out the rest of the period
        wait_s = self._last_read + self.period_s - time.monotonic()
        if wait_s > 0:
            time.sleep(wait_s)
        self._last_read = time.monotonic()
        if self.faults.lost:
            left, right = (no_signal_frame(width_px, height_px, eye) for eye in "LR")
            return StereoFrame(left, right, time.time(), False)
        T_base_head, q_rad = self.head_pose()
        t_capture_s = time.time()
        background = self._background_for(T_base_head, width_px, height_px)
        eyes = [self._eye(background[eye], eye, T_base_head, q_rad) for eye in (0, 1)]
        return StereoFrame(eyes[0], eyes[1], t_capture_s, True)

    def close(self) -> None:
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        if self._renderer is not None:
            self._renderer.join(timeout=2.0)

    # ---- the background: ray cast off the frame path ---------------------------------------
    def _background_for(self, T_base_head: F64, width_px: int, height_px: int) -> tuple[U8, U8]:
        """The newest background at this size; a moved head is re-rendered by the renderer
        thread (frames keep their rate meanwhile); a new size is rendered here, once."""
        size = (width_px, height_px)
        with self._cond:
            self._wanted = (T_base_head.copy(), size)
            latest = self._latest
            if latest is not None and latest[0] == size:
                self._cond.notify_all()
                return latest[1]
        rendered = self._render(T_base_head, size)
        with self._cond:
            self._publish(T_base_head, size, rendered)
        if self._renderer is None:
            self._renderer = threading.Thread(
                target=self._render_loop, name="sim-cameras", daemon=True
            )
            self._renderer.start()
        return rendered

    def _colours(self) -> tuple[F64, NDArray[np.bool_]]:
        """Per primitive (and a last one for "nothing hit"): colour and whether it is a plane,
        for the world's current version (a scenario may change it)."""
        cfg, self._colours_version = self.world.cfg, self.world.version
        kinds = [p.kind for p in cfg.primitives]
        bgr = np.array([KIND_BGR[k] for k in kinds] + [(0, 0, 0)], dtype=np.float64)
        return bgr, np.array([k == "plane" for k in kinds] + [False])

    def _publish(self, pose: F64, size: tuple[int, int], rendered: tuple[U8, U8]) -> None:
        self._latest, self._rendered_pose = (size, rendered), pose.copy()
        self._rendered_version = self.world.version
        self._rendered_t = time.monotonic()
        self.background_renders += 1

    def _render_loop(self) -> None:
        lower_priority()
        while not self._stop.is_set():
            with self._cond:
                self._cond.wait(timeout=0.5)
                wanted, rendered_pose, latest = self._wanted, self._rendered_pose, self._latest
            if wanted is None or latest is None or rendered_pose is None:
                continue
            pose, size = wanted
            moved = float(np.max(np.abs(pose - rendered_pose))) > 1e-4
            same_world = self._rendered_version == self.world.version
            if size == latest[0] and not moved and same_world:
                continue
            wait_s = self._rendered_t + self.render_min_period_s - time.monotonic()
            if wait_s > 0 and self._stop.wait(wait_s):
                return
            rendered = self._render(pose, size)
            with self._cond:
                self._publish(pose, size, rendered)

    # ---- rendering ---------------------------------------------------------------------------
    def eye_pose(self, T_base_head: F64, eye: int) -> tuple[F64, F64]:
        """Camera origin (3,) and rotation (3, 3) (columns x fwd, y left, z up) in the base frame;
        eye 0 is the left camera (+y)."""
        offset = np.array(CAMERA_OFFSET_HEAD_M) + np.array(
            [0.0, (0.5 - eye) * self.baseline_m, 0.0]
        )
        origin: F64 = T_base_head[:3, :3] @ offset + T_base_head[:3, 3]
        return origin, T_base_head[:3, :3]

    def _render(self, T_base_head: F64, size: tuple[int, int]) -> tuple[U8, U8]:
        width_px, height_px = size
        small_w = min(self.render_width_px, width_px)
        small_h = max(1, round(small_w * height_px / width_px))
        key = (small_w, small_h)
        dirs = self._dirs.get(key)
        if dirs is None:
            dirs = _eye_dirs_head(small_w, small_h, self.hfov_rad)
            self._dirs = {key: dirs}
        eyes: list[U8] = []
        for eye in (0, 1):
            small = self._shade(T_base_head, eye, dirs).reshape(small_h, small_w, 3)
            big = cv2.resize(small, (width_px, height_px), interpolation=cv2.INTER_LINEAR)
            eyes.append(np.asarray(big, dtype=np.uint8))
        return eyes[0], eyes[1]

    def _shade(self, T_base_head: F64, eye: int, dirs_head: F64) -> U8:
        origin, R = self.eye_pose(T_base_head, eye)
        dirs = dirs_head @ R.T
        origins = np.broadcast_to(origin, dirs.shape)
        if self._colours_version != self.world.version:
            self._prim_bgr, self._is_plane = self._colours()
        bgr, is_plane = self._prim_bgr, self._is_plane
        dist, index = self.world.raycast(origins, dirs, MAX_RANGE_M, return_index=True)
        hit = np.isfinite(dist)
        d = np.where(hit, dist, 0.0)
        points = origin + dirs * d[:, None]
        cells = np.floor(points / CHECKER_M + 0.25)  # off the faces' round coordinates
        kind = np.minimum(index, is_plane.size - 1)  # a world swapped meanwhile: clamp
        checker = (cells[:, 0] + cells[:, 1] + cells[:, 2] * ~is_plane[kind]) % 2
        light = (0.75 + 0.25 * checker) / (1.0 + 0.35 * d)
        colour = bgr[np.minimum(index, bgr.shape[0] - 1)] * light[:, None]
        sky = SKY_BGR * (0.7 + 0.3 * np.clip(dirs[:, 2], 0, 1))[:, None]
        out = np.where(hit[:, None], colour, sky)
        result: U8 = np.clip(out, 0, 255).astype(np.uint8)
        return result

    def _eye(self, background: U8, eye: int, T_base_head: F64, q_rad: F64) -> U8:
        img = background.copy()
        height_px, width_px = img.shape[:2]
        origin, R = self.eye_pose(T_base_head, eye)
        p0, p1 = self.capsules.segments(q_rad)
        c0, c1 = (p0 - origin) @ R, (p1 - origin) @ R  # camera coordinates (M, 3)
        f = (width_px / 2) / math.tan(self.hfov_rad / 2)
        order = np.argsort(-(c0[:, 0] + c1[:, 0]))  # far first
        for i in order:
            a, b = c0[i].copy(), c1[i].copy()
            if (a[0] < NEAR_M and b[0] < NEAR_M) or _carries_camera(
                a, b, self.capsules.radius_m[i]
            ):
                continue
            if a[0] < NEAR_M or b[0] < NEAR_M:  # clip the segment at the near plane
                s = (NEAR_M - a[0]) / (b[0] - a[0])
                clipped = a + s * (b - a)
                a, b = (clipped, b) if a[0] < NEAR_M else (a, clipped)
            pa = (width_px / 2 - f * a[1] / a[0], height_px / 2 - f * a[2] / a[0])
            pb = (width_px / 2 - f * b[1] / b[0], height_px / 2 - f * b[2] / b[0])
            if max(abs(pa[0]), abs(pa[1]), abs(pb[0]), abs(pb[1])) > 1e5:
                continue
            depth = 0.5 * (a[0] + b[0])
            thick = int(np.clip(2 * f * self.capsules.radius_m[i] / depth, 1, 2 * width_px))
            link = int(self.capsules.link[i])
            colour = LINK_BGR[min(link, len(LINK_BGR) - 1)]
            ia, ib = (round(pa[0]), round(pa[1])), (round(pb[0]), round(pb[1]))
            cv2.line(img, ia, ib, colour, thick)
        cv2.putText(
            img,
            "L" if eye == 0 else "R",
            (width_px - 40, height_px - 16),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.9,
            (255, 255, 255),
            2,
        )
        return img
