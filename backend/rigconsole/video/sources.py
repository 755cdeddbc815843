"""Build the configured stereo camera: the simulated pair on the simulated PTU, or two USB
cameras through OpenCV (``rig.cameras.driver``)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from rigconsole.collision import CapsuleModel
from rigconsole.config import ConsoleConfig
from rigconsole.hardware.cameras import OpenCvStereoCamera
from rigconsole.hardware.protocols import F64, StereoCamera
from rigconsole.sim.cameras import CameraFaults, SimStereoCamera
from rigconsole.sim.world import SimWorld


@dataclass(frozen=True)
class SimScene:
    """What the simulated cameras render: the world, the arm, and the head's true pose
    (T_base_head (4, 4) and the arm's joints, from the control core's state)."""

    world: SimWorld
    capsules: CapsuleModel
    head_pose: Callable[[], tuple[F64, F64]]
    faults: CameraFaults = field(default_factory=CameraFaults)  # scenario faults


def build_stereo_camera(cfg: ConsoleConfig, sim: SimScene | None) -> StereoCamera:
    cams, video = cfg.rig.cameras, cfg.video
    if cams.driver == "opencv":
        return OpenCvStereoCamera(
            cams.left_device,
            cams.right_device,
            rate_hz=video.rate_hz,
            mjpg=video.camera_mjpg,
            reopen_period_s=video.camera_reopen_period_s,
        )
    if sim is None:
        raise ValueError("rig.cameras.driver 'sim' needs the simulated rig")
    return SimStereoCamera(
        sim.world,
        sim.capsules,
        sim.head_pose,
        baseline_m=cams.baseline_m,
        hfov_deg=cams.hfov_deg,
        rate_hz=video.rate_hz,
        render_width_px=video.sim_render_width_px,
        render_max_rate_hz=video.sim_render_max_rate_hz,
        faults=sim.faults,
    )
