"""Build the configured stereo camera: the simulated pair on the simulated PTU, or two USB
cameras through OpenCV (``rig.cameras.driver``)."""

from __future__ import annotations

from rigconsole.config import ConsoleConfig
from rigconsole.hardware.cameras import OpenCvStereoCamera
from rigconsole.hardware.protocols import F64, StereoCamera
from rigconsole.hardware.registry import Devices
from rigconsole.sim.cameras import SimStereoCamera


def build_stereo_camera(cfg: ConsoleConfig, devices: Devices) -> StereoCamera:
    cams, video = cfg.rig.cameras, cfg.video
    if cams.driver == "opencv":
        return OpenCvStereoCamera(
            cams.left_device,
            cams.right_device,
            rate_hz=video.rate_hz,
            mjpg=video.camera_mjpg,
            reopen_period_s=video.camera_reopen_period_s,
        )
    sim = devices.sim
    if sim is None:
        raise ValueError("rig.cameras.driver 'sim' needs the simulated rig")

    def head_pose() -> tuple[F64, F64]:
        return sim.head_pose(), sim.arm.read_joints()

    return SimStereoCamera(
        sim.world,
        sim.capsules,
        head_pose,
        baseline_m=cams.baseline_m,
        hfov_deg=cams.hfov_deg,
        rate_hz=video.rate_hz,
        render_width_px=video.sim_render_width_px,
        render_max_rate_hz=video.sim_render_max_rate_hz,
    )
