"""The pan/tilt unit's head frame on the forearm.

Frames (``T_a_b`` is the pose of frame b in frame a, ``p_a = T_a_b @ p_b`` in homogeneous
coordinates, as ``ArmKinematics.frames`` returns ``T_base_frame_i``; functions returning one are
named ``pose_a_b``):

* ``link3``: DH frame 3 at the wrist, x3 along the forearm towards the wrist.
* ``head``: origin at the PTU rotation centre ``mount.origin_link3_m``; z ("up") is the pan
  axis ``mount.pan_axis_link3``; at pan = tilt = 0, x ("forward", where the sensors and cameras
  look) is +x3 made perpendicular to the pan axis, and y = up x forward ("left").

Positive pan turns the head left about its up axis; positive tilt looks up (a rotation about
the panned head y axis by -tilt). The IR sensors' ``offset_head_m`` and beam direction (+x)
are given in the panned and tilted head frame.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from rigconsole.config import PtuMount
from rigconsole.kinematics.arm import ArmKinematics

F64 = NDArray[np.float64]


def _rot_z(angle_rad: float) -> F64:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rot_y(angle_rad: float) -> F64:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def pose_link3_head_zero(mount: PtuMount) -> F64:
    """Rotation (3, 3) of the head frame at pan = tilt = 0 in frame 3 (columns x, y, z)."""
    up = np.asarray(mount.pan_axis_link3, dtype=np.float64)
    norm = float(np.linalg.norm(up))
    if norm < 1e-9:
        raise ValueError("ptu_mount.pan_axis_link3 must not be zero")
    up = up / norm
    forward = np.array([1.0, 0.0, 0.0]) - up[0] * up
    f_norm = float(np.linalg.norm(forward))
    if f_norm < 1e-6:
        raise ValueError("ptu_mount.pan_axis_link3 must not be parallel to the forearm (x3)")
    forward = forward / f_norm
    left = np.cross(up, forward)
    return np.column_stack([forward, left, up])


def pose_link3_head(pan_rad: float, tilt_rad: float, mount: PtuMount) -> F64:
    """Pose (4, 4) of the head frame in DH frame 3: ``p_link3 = pose_link3_head @ p_head``."""
    T = np.eye(4)
    T[:3, :3] = pose_link3_head_zero(mount) @ _rot_z(pan_rad) @ _rot_y(-tilt_rad)
    T[:3, 3] = mount.origin_link3_m
    return T


def pose_base_head(
    kin: ArmKinematics, q_rad: F64, pan_rad: float, tilt_rad: float, mount: PtuMount
) -> F64:
    """Pose (4, 4) of the head frame in the base frame: T_base_frame3(q) @ pose_link3_head."""
    T_base_link3 = kin.frames(np.asarray(q_rad, dtype=np.float64))[3]
    result: F64 = T_base_link3 @ pose_link3_head(pan_rad, tilt_rad, mount)
    return result


def head_point_to_base(base2head_T: F64, point_head_m: F64) -> F64:
    """A point (3,) or points (N, 3) in the head frame, expressed in the base frame."""
    p = np.asarray(point_head_m, dtype=np.float64)
    result: F64 = p @ base2head_T[:3, :3].T + base2head_T[:3, 3]
    return result
