"""Stereo sources: real USB cameras through OpenCV (faked at the VideoCapture level) and the
simulated pair on the PTU head."""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np

from rigconsole.clock import MonotonicClock
from rigconsole.config import load_config
from rigconsole.hardware.cameras import OpenCvStereoCamera
from rigconsole.kinematics.head import pose_base_head
from rigconsole.sim.cameras import SimStereoCamera
from rigconsole.sim.rig import SimRig


class FakeUsb:
    """A camera that can be unplugged: opens only while ``plugged``; frames are a flat colour."""

    plugged = threading.Event()

    def __init__(self, device: str) -> None:
        self.device = device
        self.open = FakeUsb.plugged.is_set()
        self.props: dict[int, float] = {}

    def isOpened(self) -> bool:  # noqa: N802 (OpenCV's name)
        return self.open

    def set(self, prop: int, value: float) -> bool:
        self.props[prop] = value
        return True

    def grab(self) -> bool:
        time.sleep(0.005)
        return self.open and FakeUsb.plugged.is_set()

    def retrieve(self) -> tuple[bool, Any]:
        return True, np.full((240, 320, 3), 200 if self.device == "0" else 100, np.uint8)

    def release(self) -> None:
        self.open = False


def _wait_signal(cam: OpenCvStereoCamera, signal: bool, timeout_s: float = 3.0) -> Any:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        frame = cam.read(640, 480)
        if frame.signal is signal:
            return frame
    raise AssertionError(f"no frame with signal={signal} in {timeout_s} s")


def test_usb_camera_shows_no_signal_until_plugged_and_recovers_after_unplug() -> None:
    FakeUsb.plugged.clear()
    cam = OpenCvStereoCamera("0", "1", rate_hz=50, reopen_period_s=0.05, open_capture=FakeUsb)
    try:
        lost = _wait_signal(cam, False)
        assert lost.left.shape == (480, 640, 3) and cam.fault is not None
        FakeUsb.plugged.set()
        live = _wait_signal(cam, True)
        # scaled to the requested size; left and right are the two devices
        assert live.left.shape == (480, 640, 3)
        assert live.left[240, 320, 0] == 200 and live.right[240, 320, 0] == 100
        FakeUsb.plugged.clear()  # unplugged mid-stream
        assert _wait_signal(cam, False).signal is False
        FakeUsb.plugged.set()
        assert _wait_signal(cam, True).signal is True
        assert cam.reopen_count >= 2
    finally:
        cam.close()


def test_usb_camera_pair_shares_one_capture_time() -> None:
    FakeUsb.plugged.set()
    cam = OpenCvStereoCamera("0", "1", rate_hz=50, reopen_period_s=0.05, open_capture=FakeUsb)
    try:
        a = _wait_signal(cam, True)
        b = _wait_signal(cam, True)
        while b is a:
            b = cam.read(640, 480)
        assert b.t_capture_s > a.t_capture_s
    finally:
        cam.close()


def _sim_camera(pan_tilt: list[float]) -> tuple[SimStereoCamera, SimRig]:
    cfg = load_config()
    sim = SimRig(cfg, MonotonicClock())
    q = np.array(cfg.arm.named_poses["scan"])

    def head_pose() -> tuple[np.ndarray, np.ndarray]:
        return pose_base_head(sim.kin, q, pan_tilt[0], pan_tilt[1], cfg.arm.ptu_mount), q

    cam = SimStereoCamera(
        sim.world,
        sim.capsules,
        head_pose,
        baseline_m=0.063,
        hfov_deg=63,
        rate_hz=1000,
        render_max_rate_hz=1000,
    )
    return cam, sim


def test_sim_cameras_render_the_world_once_per_head_pose_with_parallax() -> None:
    pan_tilt = [0.6, -0.5]
    cam, sim = _sim_camera(pan_tilt)
    try:
        first = cam.read(640, 480)
        again = cam.read(640, 480)
        time.sleep(0.05)
        assert cam.background_renders == 1  # the head did not move: no new ray casting
        assert np.array_equal(first.left, again.left)
        assert not np.array_equal(first.left, first.right)  # two viewpoints 63 mm apart
        pan_tilt[0] = 0.2  # the head turns: the renderer thread ray casts the new view
        deadline = time.monotonic() + 5
        while cam.background_renders < 2 and time.monotonic() < deadline:
            cam.read(640, 480)
        moved = cam.read(640, 480)
        assert cam.background_renders == 2
        assert not np.array_equal(moved.left, first.left)
    finally:
        cam.close()
        sim.close()
