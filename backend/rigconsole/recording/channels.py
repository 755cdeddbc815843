"""The recording's channels and how each message is encoded.

Foxglove's well-known schemas (protobuf, ``foxglove-schemas-protobuf``) wherever one fits, so
Foxglove shows them without configuration: ``/tf`` foxglove.FrameTransforms (every link of the
URDF, recording/urdf.py), ``/tcp`` foxglove.PoseInFrame, ``/joint_states`` foxglove.JointStates,
``/scans`` and ``/map`` foxglove.PointCloud, ``/events`` foxglove.Log, ``/camera/{left,right}/
video`` foxglove.CompressedVideo (H.264 Annex B, one frame a message). The console's own
records are JSON with a JSON Schema: ``/rig/servo`` (every core tick: setpoints, measured
joints, status, mode, the command's source and seq), ``/commands`` (each new command),
``/guard`` (the guard's report), ``/ptu``, ``/ranges``, ``/lease``, ``/events/detail``,
``/markers``, ``/plans``, ``/robot_description`` (the URDF text).

Times: every message's log time is Unix nanoseconds; JSON records also carry the core's
monotonic ``t_s`` and ``tick`` so a recording lines up with what the console reported.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from foxglove_schemas_protobuf.CompressedVideo_pb2 import CompressedVideo
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.JointStates_pb2 import JointStates
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from google.protobuf.descriptor_pb2 import FileDescriptorSet
from numpy.typing import NDArray

from rigconsole.recording.urdf import ROOT_LINK, Quat, QuatTransform

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class Channel:
    topic: str
    schema_name: str
    schema_encoding: str  # "protobuf" | "jsonschema"
    message_encoding: str  # "protobuf" | "json"
    schema_data: bytes


def _descriptor_set(message_class: Any) -> bytes:
    fds = FileDescriptorSet()
    seen: set[str] = set()

    def add(fd: Any) -> None:
        for dep in fd.dependencies:
            if dep.name not in seen:
                seen.add(dep.name)
                add(dep)
        fd.CopyToProto(fds.file.add())

    add(message_class.DESCRIPTOR.file)
    return bytes(fds.SerializeToString())


def _proto(topic: str, message_class: Any) -> Channel:
    name = message_class.DESCRIPTOR.full_name
    return Channel(topic, name, "protobuf", "protobuf", _descriptor_set(message_class))


def _json(topic: str, name: str, properties: dict[str, str]) -> Channel:
    types = {"num": {"type": "number"}, "int": {"type": "integer"}, "str": {"type": "string"},
             "bool": {"type": "boolean"}, "vec": {"type": "array", "items": {"type": "number"}},
             "any": {}, "num?": {"type": ["number", "null"]}, "str?": {"type": ["string", "null"]},
             "int?": {"type": ["integer", "null"]}}  # fmt: skip
    schema = {"title": name, "type": "object",
              "properties": {k: types[v] for k, v in properties.items()}}  # fmt: skip
    return Channel(topic, name, "jsonschema", "json", json.dumps(schema).encode())


SERVO = _json("/rig/servo", "rigconsole.Servo", {
    "t_s": "num", "tick": "int", "setpoint_q_rad": "vec", "setpoint_qd_rad_s": "vec",
    "measured_q_rad": "vec", "tcp_m": "vec", "status": "str", "mode": "str",
    "speed_level": "int", "speed_fraction": "num", "command_source": "str?",
    "command_seq": "int?", "command_id": "int", "phase": "str", "gripper_m": "num",
    "homed": "bool"})  # fmt: skip
COMMANDS = _json("/commands", "rigconsole.Command", {
    "t_s": "num", "tick": "int", "source": "str?", "seq": "int?", "command_id": "int",
    "mode": "str"})  # fmt: skip
GUARD = _json("/guard", "rigconsole.GuardReport", {
    "t_s": "num", "tick": "int", "status": "str", "clearance_m": "num?", "margin_m": "num",
    "required_m": "num", "closest_capsule": "str?", "closest_point_m": "any",
    "obstacle": "str", "uncertainty_m": "num", "override": "bool", "no_map": "bool",
    "unmapped": "bool", "speed_scale": "num", "reason": "str", "stops": "int"})  # fmt: skip
PTU = _json("/ptu", "rigconsole.Ptu", {"t_s": "num", "pan_rad": "num", "tilt_rad": "num",
                                       "fault": "str?"})  # fmt: skip
RANGES = _json("/ranges", "rigconsole.Ranges", {"t_s": "num", "voltages_v": "vec",
                                                "distances_m": "any", "fault": "str?"})  # fmt: skip
LEASE = _json("/lease", "rigconsole.Lease", {"kind": "str", "message": "str", "data": "any"})
EVENT_DETAIL = _json("/events/detail", "rigconsole.Event", {
    "kind": "str", "role": "str", "message": "str", "data": "any"})  # fmt: skip
MARKERS = _json("/markers", "rigconsole.Marker", {"label": "str", "by": "str"})
PLANS = _json("/plans", "rigconsole.Plan", {"id": "int", "plan": "any"})
ROBOT_DESCRIPTION = _json("/robot_description", "rigconsole.RobotDescription", {"urdf": "str"})
TF = _proto("/tf", FrameTransforms)
TCP = _proto("/tcp", PoseInFrame)
JOINT_STATES = _proto("/joint_states", JointStates)
EVENTS = _proto("/events", Log)
SCANS = _proto("/scans", PointCloud)
MAP = _proto("/map", PointCloud)
VIDEO = (_proto("/camera/left/video", CompressedVideo),
         _proto("/camera/right/video", CompressedVideo))  # fmt: skip
CAMERA_FRAMES = ("camera_left_optical", "camera_right_optical")
ALL = (SERVO, COMMANDS, GUARD, PTU, RANGES, LEASE, EVENT_DETAIL, MARKERS, PLANS,
       ROBOT_DESCRIPTION, TF, TCP, JOINT_STATES, EVENTS, SCANS, MAP, *VIDEO)  # fmt: skip
BY_TOPIC = {c.topic: c for c in ALL}


def encode_json(record: dict[str, Any]) -> bytes:
    return json.dumps(record, separators=(",", ":"), default=_plain).encode()


def _plain(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return str(value)


def finite_or_none(value: float | None) -> float | None:
    return None if value is None or not math.isfinite(value) else float(value)


def frame_transforms(t_ns: int, transforms: list[QuatTransform]) -> bytes:
    """``RobotTree.quat_transforms`` at one instant."""
    msg = FrameTransforms()
    for parent, child, (x, y, z), (qx, qy, qz, qw) in transforms:
        tf = msg.transforms.add()
        tf.timestamp.FromNanoseconds(t_ns)
        tf.parent_frame_id, tf.child_frame_id = parent, child
        tf.translation.x, tf.translation.y, tf.translation.z = x, y, z
        tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w = qx, qy, qz, qw
    return bytes(msg.SerializeToString())


def pose_in_frame(t_ns: int, t_m: tuple[float, ...], q: Quat, frame_id: str = ROOT_LINK) -> bytes:
    msg = PoseInFrame(frame_id=frame_id)
    msg.timestamp.FromNanoseconds(t_ns)
    p = msg.pose.position
    p.x, p.y, p.z = t_m
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = q
    return bytes(msg.SerializeToString())


def joint_states(t_ns: int, names: list[str], q_rad: list[float], qd_rad_s: list[float]) -> bytes:
    msg = JointStates()
    msg.timestamp.FromNanoseconds(t_ns)
    for name, q, qd in zip(names, q_rad, qd_rad_s, strict=True):
        msg.joints.add(name=name, position=q, velocity=qd)
    return bytes(msg.SerializeToString())


def point_cloud(t_ns: int, points_m: NDArray[Any], frame_id: str = ROOT_LINK) -> bytes:
    """x, y, z float32 (12 bytes a point)."""
    msg = PointCloud(frame_id=frame_id, point_stride=12)
    msg.timestamp.FromNanoseconds(t_ns)
    msg.pose.orientation.w = 1.0
    for i, name in enumerate("xyz"):
        msg.fields.add(name=name, offset=4 * i, type=PackedElementField.FLOAT32)
    msg.data = np.ascontiguousarray(points_m, dtype="<f4").reshape(-1, 3).tobytes()
    return bytes(msg.SerializeToString())


LOG_LEVELS = {"warning": Log.WARNING, "error": Log.ERROR}
_WARN_KINDS = ("stop", "fault", "lost", "refused", "failed", "interrupted", "override", "timeout")


def log_message(t_ns: int, kind: str, role: str, message: str) -> bytes:
    level = Log.WARNING if any(w in kind for w in _WARN_KINDS) else Log.INFO
    msg = Log(level=level, message=message, name=f"{kind} ({role})")
    msg.timestamp.FromNanoseconds(t_ns)
    return bytes(msg.SerializeToString())


def compressed_video(t_ns: int, eye: int, data: bytes) -> bytes:
    msg = CompressedVideo(frame_id=CAMERA_FRAMES[eye], data=data, format="h264")
    msg.timestamp.FromNanoseconds(t_ns)
    return bytes(msg.SerializeToString())
