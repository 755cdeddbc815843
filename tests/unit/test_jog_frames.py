"""xyz jogging in the base, tool and camera (PTU) frames: "forward" in the camera frame moves
the TCP along the cameras' view direction, whatever the base rotation and the PTU's pan (the
seed's xyz jogging was awkward beyond +-45 deg of base rotation, its section 6.3)."""

from __future__ import annotations

import numpy as np
import pytest

from rigconsole.config import load_config
from rigconsole.control.commands import R_LINK5_TOOL, JogFrame, Mode, VelocityCommand
from rigconsole.control.servo import ServoParams, desired_velocity, jog_rotation_base
from rigconsole.kinematics.arm import ArmKinematics
from rigconsole.kinematics.head import pose_base_head, pose_link3_head

CFG = load_config()
KIN = ArmKinematics(CFG.arm)
P = ServoParams.from_config(CFG.arm, CFG.servo)
SCAN = np.array(CFG.arm.named_poses["scan"])


def tcp_velocity(cmd: VelocityCommand, q: np.ndarray) -> np.ndarray:
    qd, _ = desired_velocity(cmd, q, 0.0, 0.25, P, KIN)
    v: np.ndarray = KIN.task_jacobian(q)[:3] @ qd
    return v


def camera_command(axes: tuple[float, ...], pan: float, tilt: float) -> VelocityCommand:
    R = pose_link3_head(pan, tilt, CFG.arm.ptu_mount)[:3, :3]
    return VelocityCommand(Mode.XYZ, axes, 0.0, 1.0, frame=JogFrame.CAMERA, R_link3_camera=R)  # type: ignore[arg-type]


def unit(v: np.ndarray) -> np.ndarray:
    out: np.ndarray = v / np.linalg.norm(v)
    return out


@pytest.mark.parametrize(
    ("base_rad", "pan_rad", "tilt_rad"),
    [(0.0, 0.0, 0.0), (1.2, 0.0, -0.2), (-1.4, 0.6, 0.1), (0.8, -0.9, -0.4)],
)
def test_forward_in_the_camera_frame_moves_the_tcp_along_the_view_direction(
    base_rad: float, pan_rad: float, tilt_rad: float
) -> None:
    q = SCAN.copy()
    q[0] = base_rad
    view = pose_base_head(KIN, q, pan_rad, tilt_rad, CFG.arm.ptu_mount)[:3, 0]
    v = tcp_velocity(camera_command((0.5, 0.0, 0.0, 0.0, 0.0), pan_rad, tilt_rad), q)
    assert float(unit(v) @ view) > 0.999
    # left in the image is the head's y, up its z
    head = pose_base_head(KIN, q, pan_rad, tilt_rad, CFG.arm.ptu_mount)[:3, :3]
    left = tcp_velocity(camera_command((0.0, 0.5, 0.0, 0.0, 0.0), pan_rad, tilt_rad), q)
    up = tcp_velocity(camera_command((0.0, 0.0, 0.5, 0.0, 0.0), pan_rad, tilt_rad), q)
    assert float(unit(left) @ head[:, 1]) > 0.999
    assert float(unit(up) @ head[:, 2]) > 0.999


def test_the_same_camera_jog_differs_from_a_base_jog_once_the_base_has_turned() -> None:
    q = SCAN.copy()
    q[0] = 1.2  # beyond the seed's +-45 deg: base x is now sideways for the operator
    base = VelocityCommand(Mode.XYZ, (0.5, 0.0, 0.0, 0.0, 0.0), 0.0, 1.0)
    cam = camera_command((0.5, 0.0, 0.0, 0.0, 0.0), 0.0, 0.0)
    assert float(unit(tcp_velocity(base, q)) @ np.array([1.0, 0.0, 0.0])) > 0.999
    assert float(unit(tcp_velocity(cam, q)) @ unit(tcp_velocity(base, q))) < 0.5


def test_forward_in_the_tool_frame_moves_the_tcp_along_the_gripper_approach() -> None:
    for q0 in (0.0, 1.0, -1.3):
        q = SCAN.copy()
        q[0] = q0
        T = KIN.frames(q)
        approach = unit(T[5, :3, 3] - T[4, :3, 3])  # wrist -> TCP
        cmd = VelocityCommand(Mode.XYZ, (0.5, 0.0, 0.0, 0.0, 0.0), 0.0, 1.0, frame=JogFrame.TOOL)
        assert float(unit(tcp_velocity(cmd, q)) @ approach) > 0.999
        assert np.linalg.det(jog_rotation_base(cmd, q, KIN)) == pytest.approx(1.0)
    assert np.linalg.det(R_LINK5_TOOL) == pytest.approx(1.0)


def test_a_base_frame_jog_is_unchanged_and_a_camera_jog_needs_the_camera() -> None:
    cmd = VelocityCommand(Mode.XYZ, (0.5, 0.0, 0.0, 0.0, 0.0), 0.0, 1.0)
    assert np.array_equal(jog_rotation_base(cmd, SCAN, KIN), np.eye(3))
    with pytest.raises(ValueError, match="camera"):
        VelocityCommand(Mode.XYZ, (0.5, 0, 0, 0, 0), 0.0, 1.0, frame=JogFrame.CAMERA)
