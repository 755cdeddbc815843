"""The arm as a URDF, generated from the configuration (``GET /api/robot/urdf``, and in every
recording): the DH table, the joint limits, the capsule collision model as visual and collision
shapes, the PTU (pan and tilt joints) with its cameras and IR sensors as links.

Frames. ``base_link`` is DH frame 0 and ``link{i}`` is DH frame i (``ArmKinematics.frames``):
a DH row A_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i) becomes a revolute joint about z (named
after the joint: base, shoulder, elbow, pitch, roll) into ``{joint}_rotor``, then a fixed joint
carrying Tz(d) Tx(a) Rx(alpha) into ``link{i}``. ``ptu_head`` is the head frame of
kinematics/head.py (x forward, y left, z up): revolute ``ptu_pan`` about its up axis and
``ptu_tilt`` about -y. Each camera has a body frame (x forward) and an ``_optical`` frame
(z forward, x right, y down: what foxglove.CompressedVideo's ``frame_id`` names).

The same tree computes every link's transform for the recording's ``/tf`` (:meth:`transforms`),
so Foxglove and the URDF agree by construction; the tests hold both to kinematics/.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from xml.sax.saxutils import quoteattr

import numpy as np
from numpy.typing import NDArray

from rigconsole.config import ArmConfig, CameraConfig, ConsoleConfig
from rigconsole.kinematics.head import pose_link3_head_zero
from rigconsole.sim.cameras import CAMERA_OFFSET_HEAD_M  # where the pair sits on the head

F64 = NDArray[np.float64]
ROOT_LINK = "base_link"
DEFAULT_PTU_LIMITS_RAD = (-2.77, 2.77, -0.81, 0.52)  # PTU-D46 pan/tilt (core/devices.py)
PTU_SPEED_RAD_S = 1.0
# optical from body (x forward, y left, z up): z forward, x right, y down
_OPTICAL_RPY = (-math.pi / 2, 0.0, -math.pi / 2)


@dataclass(frozen=True)
class Joint:
    name: str
    parent: str
    child: str
    origin: F64  # T_parent_joint (4, 4): where the joint frame sits in the parent link
    revolute: bool = False
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    lower_rad: float = 0.0
    upper_rad: float = 0.0
    velocity_rad_s: float = 0.0


@dataclass(frozen=True)
class Shape:
    """A sphere (length 0) or a cylinder along its origin's z, in its link's frame."""

    name: str
    origin: F64  # T_link_shape (4, 4)
    radius_m: float
    length_m: float = 0.0
    group: str = ""


Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]  # x, y, z, w
QuatTransform = tuple[str, str, tuple[float, ...], Quat]


def quaternion(R: F64) -> Quat:
    """(x, y, z, w) of a rotation matrix (Shepperd's method, plain floats)."""
    (a, b, c), (d, e, f), (g, h, i) = R.tolist()
    t = a + e + i
    if t > 0:
        s = 2.0 * math.sqrt(t + 1.0)
        return ((h - f) / s, (c - g) / s, (d - b) / s, s / 4)
    if a >= e and a >= i:
        s = 2.0 * math.sqrt(1.0 + a - e - i)
        return (s / 4, (b + d) / s, (c + g) / s, (h - f) / s)
    if e >= i:
        s = 2.0 * math.sqrt(1.0 + e - a - i)
        return ((b + d) / s, s / 4, (f + h) / s, (c - g) / s)
    s = 2.0 * math.sqrt(1.0 + i - a - e)
    return ((c + g) / s, (f + h) / s, s / 4, (d - b) / s)


def quat_mul(p: Quat, q: Quat) -> Quat:
    px, py, pz, pw = p
    qx, qy, qz, qw = q
    return (pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
            pw * qw - px * qx - py * qy - pz * qz)  # fmt: skip


def quat_rotate(q: Quat, v: tuple[float, ...]) -> Vec3:
    x, y, z, w = q
    vx, vy, vz = v
    tx, ty, tz = 2 * (y * vz - z * vy), 2 * (z * vx - x * vz), 2 * (x * vy - y * vx)
    return (vx + w * tx + y * tz - z * ty, vy + w * ty + z * tx - x * tz,
            vz + w * tz + x * ty - y * tx)  # fmt: skip


def compose(transforms: list[QuatTransform], link: str) -> tuple[Vec3, Quat]:
    """The pose of ``link`` in the root frame from :meth:`RobotTree.quat_transforms`."""
    poses: dict[str, tuple[Vec3, Quat]] = {ROOT_LINK: ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))}
    for parent, child, t, q in transforms:
        if parent in poses:
            pt, pq = poses[parent]
            r = quat_rotate(pq, t)
            poses[child] = ((pt[0] + r[0], pt[1] + r[1], pt[2] + r[2]), quat_mul(pq, q))
            if child == link:
                break
    return poses[link]


@dataclass
class RobotTree:
    joints: list[Joint]
    shapes: dict[str, list[Shape]] = field(default_factory=dict)
    _quat_origins: list[tuple[tuple[float, ...], Quat]] = field(default_factory=list)

    @property
    def links(self) -> list[str]:
        return [ROOT_LINK, *(j.child for j in self.joints)]

    @property
    def movable(self) -> list[str]:
        return [j.name for j in self.joints if j.revolute]

    def transforms(self, values_rad: dict[str, float]) -> list[tuple[str, str, F64]]:
        """(parent, child, T_parent_child) of every joint at these joint values (0 if absent)."""
        out = []
        for j in self.joints:
            T = j.origin
            if j.revolute:
                T = T @ _rotation(j.axis, values_rad.get(j.name, 0.0))
            out.append((j.parent, j.child, T))
        return out

    def quat_transforms(self, values_rad: dict[str, float]) -> list[QuatTransform]:
        """:meth:`transforms` as (parent, child, translation, quaternion (x, y, z, w)), in plain
        floats: a revolute joint turns about its frame's origin, so its translation is the
        origin's and its rotation the origin's times the axis rotation (cheap enough to run
        every servo tick; held to :meth:`transforms` by the tests)."""
        if not self._quat_origins:
            self._quat_origins = [
                (tuple(float(v) for v in j.origin[:3, 3]), quaternion(j.origin[:3, :3]))
                for j in self.joints
            ]
        out = []
        for j, (t, q) in zip(self.joints, self._quat_origins, strict=True):
            if j.revolute:
                half = 0.5 * values_rad.get(j.name, 0.0)
                s = math.sin(half)
                q = quat_mul(q, (j.axis[0] * s, j.axis[1] * s, j.axis[2] * s, math.cos(half)))
            out.append((j.parent, j.child, t, q))
        return out

    def poses_root(self, values_rad: dict[str, float]) -> dict[str, F64]:
        """T_base_link_link for every link (the joints are listed parents first)."""
        poses = {ROOT_LINK: np.eye(4)}
        for parent, child, T in self.transforms(values_rad):
            poses[child] = poses[parent] @ T
        return poses


def _rotation(axis: tuple[float, float, float], angle_rad: float) -> F64:
    """4x4 rotation about a unit ``axis`` (Rodrigues)."""
    k = np.asarray(axis, dtype=np.float64)
    k = k / np.linalg.norm(k)
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    T = np.eye(4)
    T[:3, :3] = np.eye(3) + math.sin(angle_rad) * K + (1 - math.cos(angle_rad)) * (K @ K)
    return T


def _pose(xyz: tuple[float, ...] | F64, R: F64 | None = None) -> F64:
    T = np.eye(4)
    T[:3, 3] = np.asarray(xyz, dtype=np.float64)
    if R is not None:
        T[:3, :3] = R
    return T


def rpy_matrix(roll: float, pitch: float, yaw: float) -> F64:
    """URDF's rpy: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    Rx = _rotation((1.0, 0.0, 0.0), roll)[:3, :3]
    Ry = _rotation((0.0, 1.0, 0.0), pitch)[:3, :3]
    Rz = _rotation((0.0, 0.0, 1.0), yaw)[:3, :3]
    result: F64 = Rz @ Ry @ Rx
    return result


def rpy_of(R: F64) -> tuple[float, float, float]:
    """The inverse of :func:`rpy_matrix` (roll 0 at gimbal lock)."""
    if abs(R[2, 0]) < 1.0 - 1e-12:
        pitch = math.asin(-R[2, 0])
        return math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0])
    pitch = math.copysign(math.pi / 2, -R[2, 0])
    return 0.0, pitch, math.atan2(-R[0, 1], R[1, 1])


def _segment_origin(p0: F64, p1: F64) -> F64:
    """A frame at the segment's middle with z along it."""
    d = p1 - p0
    z = d / np.linalg.norm(d)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return _pose((p0 + p1) / 2, np.column_stack([x, np.cross(z, x), z]))


def _capsule_shapes(arm: ArmConfig) -> dict[str, list[Shape]]:
    """Each capsule as a cylinder and two end spheres (URDF has no capsule), on its DH link."""
    shapes: dict[str, list[Shape]] = {}
    for c in arm.capsules:
        link = ROOT_LINK if c.link == 0 else f"link{c.link}"
        p0, p1 = np.asarray(c.p0_m, dtype=np.float64), np.asarray(c.p1_m, dtype=np.float64)
        length = float(np.linalg.norm(p1 - p0))
        parts = [Shape(f"{c.name}_end0", _pose(p0), c.radius_m, group=c.group)]
        if length > 1e-9:
            mid = _segment_origin(p0, p1)
            parts += [
                Shape(f"{c.name}_body", mid, c.radius_m, length, c.group),
                Shape(f"{c.name}_end1", _pose(p1), c.radius_m, group=c.group),
            ]
        shapes.setdefault(link, []).extend(parts)
    return shapes


def _arm_joints(arm: ArmConfig) -> list[Joint]:
    joints: list[Joint] = []
    parent = ROOT_LINK
    for i, (row, lim) in enumerate(zip(arm.dh, arm.joints, strict=True), start=1):
        rotor = f"{lim.name}_rotor"
        joints.append(Joint(lim.name, parent, rotor, np.eye(4), True, (0.0, 0.0, 1.0),
                            lim.min_rad, lim.max_rad, lim.max_speed_rad_s))  # fmt: skip
        dh = _pose((row.a_m, 0.0, row.d_m), rpy_matrix(row.alpha_rad, 0.0, 0.0))
        joints.append(Joint(f"{lim.name}_dh", rotor, f"link{i}", dh))
        parent = f"link{i}"
    joints.append(Joint("tcp_fixed", parent, "tcp", np.eye(4)))
    return joints


def _head_joints(
    arm: ArmConfig,
    cameras: CameraConfig,
    sensor_offsets_head_m: list[tuple[float, float, float]],
    ptu_limits_rad: tuple[float, float, float, float],
) -> list[Joint]:
    pmin, pmax, tmin, tmax = ptu_limits_rad
    mount = _pose(arm.ptu_mount.origin_link3_m, pose_link3_head_zero(arm.ptu_mount))
    joints = [
        Joint("ptu_pan", "link3", "ptu_pan_link", mount, True, (0.0, 0.0, 1.0), pmin, pmax,
              PTU_SPEED_RAD_S),
        Joint("ptu_tilt", "ptu_pan_link", "ptu_head", np.eye(4), True, (0.0, -1.0, 0.0),
              tmin, tmax, PTU_SPEED_RAD_S),
    ]  # fmt: skip
    optical = rpy_matrix(*_OPTICAL_RPY)
    for side, sign in (("left", 0.5), ("right", -0.5)):
        xyz = np.asarray(CAMERA_OFFSET_HEAD_M) + np.array([0.0, sign * cameras.baseline_m, 0.0])
        cam = f"camera_{side}"
        joints.append(Joint(f"{cam}_fixed", "ptu_head", cam, _pose(xyz)))
        joints.append(
            Joint(f"{cam}_optical_fixed", cam, f"{cam}_optical", _pose((0, 0, 0), optical))
        )
    for i, offset in enumerate(sensor_offsets_head_m):
        joints.append(Joint(f"ir{i}_fixed", "ptu_head", f"ir{i}", _pose(offset)))
    return joints


def robot_tree(
    arm: ArmConfig,
    cameras: CameraConfig,
    sensor_offsets_head_m: list[tuple[float, float, float]],
    ptu_limits_rad: tuple[float, float, float, float] = DEFAULT_PTU_LIMITS_RAD,
) -> RobotTree:
    joints = _arm_joints(arm) + _head_joints(arm, cameras, sensor_offsets_head_m, ptu_limits_rad)
    shapes = _capsule_shapes(arm)
    shapes.setdefault("ptu_head", []).append(Shape("ptu_body", np.eye(4), 0.03, 0.05, "ptu"))
    return RobotTree(joints, shapes)


def _num(v: float) -> str:
    return repr(float(v))


def _origin_xml(T: F64) -> str:
    xyz = " ".join(_num(v) for v in T[:3, 3])
    rpy = " ".join(_num(v) for v in rpy_of(T[:3, :3]))
    return f'<origin xyz="{xyz}" rpy="{rpy}"/>'


def _shape_xml(s: Shape) -> str:
    if s.length_m > 0:
        geom = f'<cylinder radius="{_num(s.radius_m)}" length="{_num(s.length_m)}"/>'
    else:
        geom = f'<sphere radius="{_num(s.radius_m)}"/>'
    material = "gripper" if s.group == "gripper" else "arm"
    body = f"{_origin_xml(s.origin)}<geometry>{geom}</geometry>"
    return (
        f'    <visual name={quoteattr(s.name)}>{body}<material name="{material}"/></visual>\n'
        f"    <collision name={quoteattr(s.name)}>{body}</collision>\n"
    )


def _joint_xml(j: Joint) -> str:
    kind = "revolute" if j.revolute else "fixed"
    out = [f"  <joint name={quoteattr(j.name)} type=\"{kind}\">",
           f"    <parent link={quoteattr(j.parent)}/><child link={quoteattr(j.child)}/>",
           f"    {_origin_xml(j.origin)}"]  # fmt: skip
    if j.revolute:
        out.append(f'    <axis xyz="{" ".join(_num(v) for v in j.axis)}"/>')
        out.append(f'    <limit lower="{_num(j.lower_rad)}" upper="{_num(j.upper_rad)}" '
                   f'effort="10.0" velocity="{_num(j.velocity_rad_s)}"/>')  # fmt: skip
    out.append("  </joint>")
    return "\n".join(out) + "\n"


def urdf_xml(tree: RobotTree, name: str = "rigconsole_arm") -> str:
    parts = [
        '<?xml version="1.0"?>\n',
        f"<robot name={quoteattr(name)}>\n",
        '  <material name="arm"><color rgba="0.6 0.62 0.66 1"/></material>\n',
        '  <material name="gripper"><color rgba="0.95 0.55 0.1 1"/></material>\n',
    ]
    for link in tree.links:
        shapes = tree.shapes.get(link, [])
        parts.append(f"  <link name={quoteattr(link)}>\n")
        parts.extend(_shape_xml(s) for s in shapes)
        parts.append("  </link>\n")
    parts.extend(_joint_xml(j) for j in tree.joints)
    parts.append("</robot>\n")
    return "".join(parts)


def console_tree(
    cfg: ConsoleConfig, ptu_limits_rad: tuple[float, float, float, float] | None = None
) -> RobotTree:
    """The console's arm, PTU, cameras and IR sensors (``ptu_limits_rad``: the PTU's own)."""
    offsets = [s.offset_head_m for s in cfg.rig.range.sensors]
    return robot_tree(cfg.arm, cfg.rig.cameras, offsets, ptu_limits_rad or DEFAULT_PTU_LIMITS_RAD)
