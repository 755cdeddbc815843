"""What the replay page (frontend/replay.html) needs from a recording: a timeline (the arm's
frames, the guard's clearance and margin, the HUD's values, events and markers, decimated to
``rate_hz``) and one eye's picture at any time (decoded from the last keyframe before it)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import av
import cv2
import numpy as np
from foxglove_schemas_protobuf.CompressedVideo_pb2 import CompressedVideo
from mcap.reader import make_reader

from rigconsole.kinematics.arm import ArmKinematics
from rigconsole.recording.channels import VIDEO
from rigconsole.recording.inspect import complete, read_messages

_IDR, _SPS = 5, 7


def is_keyframe(annexb: bytes) -> bool:
    """An H.264 access unit (Annex B) holding an IDR slice or the SPS before one."""
    i = annexb.find(b"\x00\x00\x01")
    while i >= 0 and i + 3 < len(annexb):
        if annexb[i + 3] & 0x1F in (_IDR, _SPS):
            return True
        i = annexb.find(b"\x00\x00\x01", i + 3)
    return False


def _decimated(samples: list[tuple[int, dict[str, Any]]], period_ns: int) -> list[Any]:
    out, last = [], -(1 << 62)
    for t, rec in samples:
        if t - last >= period_ns:
            out.append((t, rec))
            last = t
    return out


def _collect(path: Path) -> dict[str, Any]:
    """The timeline's topics, in log-time order, and the first message's time."""
    got: dict[str, Any] = {"servo": [], "guard": [], "events": [], "markers": [], "video": set()}
    t0: int | None = None
    for r in read_messages(path):
        t = r.message.log_time
        t0 = t if t0 is None else min(t0, t)
        topic = r.channel.topic
        if topic == "/rig/servo":
            got["servo"].append((t, json.loads(r.message.data)))
        elif topic == "/guard":
            got["guard"].append((t, json.loads(r.message.data)))
        elif topic == "/events/detail":
            e = json.loads(r.message.data)
            got["events"].append({"t_ns": t, "kind": e["kind"], "role": e["role"],
                                  "message": e["message"]})  # fmt: skip
        elif topic == "/markers":
            got["markers"].append({"t_ns": t, **json.loads(r.message.data)})
        elif topic.startswith("/camera/"):
            got["video"].add(topic)
    got["t0"] = t0 or 0
    return got


def timeline(path: Path, kin: ArmKinematics, rate_hz: float = 20.0) -> dict[str, Any]:
    """Servo samples (time, measured joints, status, TCP, the DH frames' origins), guard samples
    (clearance, margin, status), events and markers; times in ns from the first message."""
    got = _collect(path)
    servo, guard, events, markers, videos = (
        got["servo"], got["guard"], got["events"], got["markers"], got["video"])  # fmt: skip
    period = int(1e9 / rate_hz)
    servo_d, guard_d = _decimated(servo, period), _decimated(guard, period)
    q = np.array([rec["measured_q_rad"] for _, rec in servo_d]).reshape(-1, 5)
    frames = kin.frames(q)[:, :, :3, 3] if len(q) else np.empty((0, 6, 3))
    base = got["t0"]
    return {
        "start_unix_ns": base,
        "end_unix_ns": max([t for t, _ in servo] + [base]),
        "servo": [
            {
                "t_ns": t - base,
                "q_rad": rec["measured_q_rad"],
                "status": rec["status"],
                "mode": rec["mode"],
                "tcp_m": rec["tcp_m"],
                "phase": rec["phase"],
                "frames_m": np.round(frames[i], 5).tolist(),
            }
            for i, (t, rec) in enumerate(servo_d)
        ],
        "guard": [
            {
                "t_ns": t - base,
                "clearance_m": g["clearance_m"],
                "margin_m": g["margin_m"],
                "status": g["status"],
            }
            for t, g in guard_d
        ],
        "events": [{**e, "t_ns": e["t_ns"] - base} for e in events],
        "markers": [{**m, "t_ns": m["t_ns"] - base} for m in markers],
        "video": sorted(videos),
    }


def _since_keyframe(path: Path, topic: str, t_ns: int) -> list[bytes]:
    """One eye's access units from the last keyframe at or before ``t_ns`` up to it (read
    backwards through the chunk index; a slow encoder's keyframes can be far apart)."""
    units: list[bytes] = []
    if complete(path):
        with open(path, "rb") as f:
            found = make_reader(f).iter_messages(topics=[topic], ending_at=t_ns, reverse=True)
            for _, _, m in found:
                units.append(CompressedVideo.FromString(m.data).data)
                if is_keyframe(units[-1]):
                    return units[::-1]
        return []
    for r in read_messages(path):  # an unfinished file: forward from the start
        if r.channel.topic == topic and r.message.log_time <= t_ns:
            data = CompressedVideo.FromString(r.message.data).data
            units = [data] if is_keyframe(data) else [*units, data] if units else []
    return units


def _first_keyframe(path: Path, topic: str) -> list[bytes]:
    for r in read_messages(path):
        if r.channel.topic == topic:
            data = CompressedVideo.FromString(r.message.data).data
            if is_keyframe(data):
                return [data]
    return []


def frame_jpeg(path: Path, eye: int, t_unix_ns: int) -> bytes | None:
    """One eye's picture at ``t_unix_ns``: decoded from the last keyframe at or before it (or,
    before the video's first keyframe, that keyframe's picture)."""
    topic = VIDEO[eye].topic
    packets = _since_keyframe(path, topic, t_unix_ns) or _first_keyframe(path, topic)
    if not packets:
        return None
    codec = av.CodecContext.create("h264", "r")
    last = None
    for data in packets:
        for frame in codec.decode(av.Packet(data)):
            last = frame
    if last is None:
        return None
    ok, jpeg = cv2.imencode(".jpg", last.to_ndarray(format="bgr24"), [cv2.IMWRITE_JPEG_QUALITY, 80])
    return bytes(jpeg.tobytes()) if ok else None
