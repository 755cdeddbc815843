"""The flight recorder against the running console (services/recorder.py): what the console
did is in the recording, read back with mcap's reader. Same joint values at the same ticks and
times as the console's state reported, each channel with its Foxglove or rigconsole schema, the
transforms agreeing with the TCP, commands with their source and seq, events and markers, the
URDF, and both eyes' H.264 packets decoding with PyAV into the frames the console stamped."""

from __future__ import annotations

import itertools
import json
import time
from pathlib import Path
from typing import Any

import av
import numpy as np
import pytest
from foxglove_schemas_protobuf.CompressedVideo_pb2 import CompressedVideo
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.JointStates_pb2 import JointStates
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from mcap.reader import make_reader

from rigconsole.video import barcode
from support.app import OP, SUP, acknowledge_unmapped, console, home, wait_for

pytestmark = pytest.mark.timeout(600)  # one console session, recorded (a loaded machine is slow)
SCHEMAS = {
    "/rig/servo": "rigconsole.Servo",
    "/joint_states": "foxglove.JointStates",
    "/tcp": "foxglove.PoseInFrame",
    "/tf": "foxglove.FrameTransforms",
    "/commands": "rigconsole.Command",
    "/guard": "rigconsole.GuardReport",
    "/ptu": "rigconsole.Ptu",
    "/ranges": "rigconsole.Ranges",
    "/events": "foxglove.Log",
    "/events/detail": "rigconsole.Event",
    "/lease": "rigconsole.Lease",
    "/markers": "rigconsole.Marker",
    "/robot_description": "rigconsole.RobotDescription",
    "/map": "foxglove.PointCloud",
    "/camera/left/video": "foxglove.CompressedVideo",
    "/camera/right/video": "foxglove.CompressedVideo",
}
CONFIG = """
[recorder]
video = "always"
flush_interval_s = 0.2
"""


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """One recorded session: home, jog, a PTU move, a marker; the states the console reported."""
    tmp = tmp_path_factory.mktemp("recorder")
    cfg = tmp / "recorder.toml"
    cfg.write_text(CONFIG)
    seen: list[dict[str, Any]] = []
    with console(tmp, config_file=cfg) as client:
        assert client.get("/api/recording", headers=SUP).json()["active"] is True
        home(client)
        acknowledge_unmapped(client)
        jog = {"mode": "joint", "velocity": [0.6, -0.3, 0.2, 0.0, 0.5], "duration_s": 1.0}
        assert client.post("/api/robot/jog", headers=OP, json=jog).status_code == 200
        assert (
            client.put("/api/ptu", headers=OP, json={"pan_rad": 0.3, "tilt_rad": -0.1}).status_code
            == 200
        )
        for _ in range(20):
            s = client.get("/api/state", headers=OP).json()
            robot = s["robot"]
            seen.append({"tick": s["loop"]["tick"], "t_s": s["loop"]["t_s"],
                         "q_rad": robot["q_rad"], "setpoint": robot["setpoint_q_rad"]})  # fmt: skip
            time.sleep(0.05)
        # an operator page connects (it takes the control lease) and leaves (it is released)
        with client.websocket_connect("/ws/teleop?label=pilot", headers=OP) as ws:
            ws.receive_json()
        wait_for(lambda: client.get("/api/events?kind=lease_released", headers=OP).json()["events"])
        marker = client.post("/api/recording/markers", headers=OP, json={"label": "look here"})
        assert marker.status_code == 201
        wait_for(lambda: client.get("/api/recording", headers=OP).json()["messages"] > 0)
        name = client.get("/api/recording", headers=OP).json()["file"]
        # the file being written downloads, readable up to its last chunk
        partial = client.get(f"/api/recordings/{name}", headers=SUP)
        assert partial.status_code == 200 and partial.content[:8] == b"\x89MCAP0\r\n"
        off = client.put("/api/recording", headers=OP, json={"active": False})
        assert off.status_code == 200 and off.json()["active"] is False
        wait_for(lambda: client.get("/api/recording", headers=OP).json()["file"] is None)
        listed = client.get("/api/recordings", headers=SUP).json()
        info = client.get(f"/api/recordings/{name}/info", headers=SUP).json()
        status = client.get("/api/recording", headers=OP).json()
    return {"dir": tmp / "recordings", "name": name, "seen": seen, "listed": listed,
            "info": info, "marker": marker.json(), "status": status}  # fmt: skip


def _messages(path: Path) -> dict[str, list[tuple[int, bytes]]]:
    out: dict[str, list[tuple[int, bytes]]] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        schemas = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        for topic, schema in SCHEMAS.items():
            assert schemas.get(topic) == schema, topic
        for _, channel, message in reader.iter_messages(log_time_order=True):
            out.setdefault(channel.topic, []).append((message.log_time, message.data))
    return out


@pytest.fixture(scope="module")
def recorded(session: dict[str, Any]) -> dict[str, list[tuple[int, bytes]]]:
    return _messages(session["dir"] / session["name"])


def test_recording_holds_the_joint_values_the_console_reported_at_the_same_ticks(session, recorded):
    servo = {r["tick"]: (t, r) for t, r in ((t, json.loads(d)) for t, d in recorded["/rig/servo"])}
    matched = 0
    for s in session["seen"]:
        if s["tick"] in servo:
            _, rec = servo[s["tick"]]
            assert rec["measured_q_rad"] == s["q_rad"]
            assert rec["setpoint_q_rad"] == s["setpoint"]
            assert rec["t_s"] == s["t_s"]
            matched += 1
    # the recorder reads the newest snapshot (newest wins, as every reader): a web process
    # busier than the core can miss a tick, never record a wrong one
    assert matched >= 5
    ticks = sorted(servo)
    print("tick coverage", len(ticks) / (ticks[-1] - ticks[0] + 1))
    moved = [servo[k][1]["measured_q_rad"][0] for k in ticks]
    assert max(moved) - min(moved) > 0.03  # the jog (at the unmapped speed cap) is in it
    # log times follow the core's clock: monotonic ticks, 10 ms apart at 100 Hz
    for a, b in itertools.pairwise(ticks):
        dt_ns = servo[b][0] - servo[a][0]
        dt_s = servo[b][1]["t_s"] - servo[a][1]["t_s"]
        assert abs(dt_ns / 1e9 - dt_s) < 1e-6


def test_joint_states_tcp_and_transforms_agree_with_the_servo_record(recorded):
    servo = {t: json.loads(d) for t, d in recorded["/rig/servo"]}
    for t, data in recorded["/joint_states"][::25]:
        js = JointStates.FromString(data)
        assert [j.name for j in js.joints] == ["base", "shoulder", "elbow", "pitch", "roll"]
        assert [j.position for j in js.joints] == servo[t]["measured_q_rad"]
    for t, data in recorded["/tcp"][::25]:
        p = PoseInFrame.FromString(data).pose.position
        assert np.allclose([p.x, p.y, p.z], servo[t]["tcp_m"], atol=1e-12)
    for t, data in recorded["/tf"][::10]:
        tfs = FrameTransforms.FromString(data).transforms
        poses = {"base_link": np.eye(4)}
        for tf in tfs:  # parents first: compose down to the tcp
            q = [tf.rotation.w, tf.rotation.x, tf.rotation.y, tf.rotation.z]
            T = np.eye(4)
            T[:3, :3] = _rotation(q)
            T[:3, 3] = [tf.translation.x, tf.translation.y, tf.translation.z]
            poses[tf.child_frame_id] = poses[tf.parent_frame_id] @ T
        assert {"ptu_head", "camera_left_optical", "camera_right_optical", "ir0"} <= set(poses)
        assert np.allclose(poses["tcp"][:3, 3], servo[t]["tcp_m"], atol=1e-9)


def _rotation(q: list[float]) -> np.ndarray:
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])  # fmt: skip


def test_commands_events_markers_and_the_urdf_are_recorded(session, recorded):
    commands = [json.loads(d) for _, d in recorded["/commands"]]
    assert any(c["source"] == "api" for c in commands)
    kinds = [json.loads(d)["kind"] for _, d in recorded["/events/detail"]]
    assert {"home", "recording_marker"} <= set(kinds)
    logs = [Log.FromString(d) for _, d in recorded["/events"]]
    assert any(entry.message == "marker: look here" for entry in logs)
    [(t_marker, marker)] = recorded["/markers"]
    assert json.loads(marker) == {"label": "look here", "by": "operator"}
    assert t_marker == session["marker"]["t_unix_ns"]
    ptu = [json.loads(d) for _, d in recorded["/ptu"]]
    assert abs(ptu[-1]["pan_rad"] - 0.3) < 0.01  # the PTU move, as the device reported it
    guard = json.loads(recorded["/guard"][-1][1])
    assert {"status", "clearance_m", "margin_m", "closest_point_m"} <= set(guard)
    lease = [json.loads(d)["kind"] for _, d in recorded["/lease"]]
    assert lease[:1] == ["lease_acquired"] and "lease_released" in lease
    urdf = json.loads(recorded["/robot_description"][0][1])["urdf"]
    assert urdf.startswith("<?xml") and 'joint name="ptu_tilt"' in urdf
    info = session["info"]
    assert info["complete"] is True and info["markers"][0]["label"] == "look here"
    assert {c["topic"] for c in info["channels"]} >= set(SCHEMAS)
    assert session["listed"][0]["name"] == session["name"]
    assert session["status"]["dropped"] == 0


def test_both_eyes_decode_with_pyav_into_the_stamped_frames(recorded):
    counters = []
    for eye, topic in enumerate(("/camera/left/video", "/camera/right/video")):
        codec = av.CodecContext.create("h264", "r")
        stamps = []
        for _, data in recorded[topic]:
            msg = CompressedVideo.FromString(data)
            assert msg.format == "h264" and msg.frame_id.endswith("_optical")
            for frame in codec.decode(av.Packet(msg.data)):
                assert (frame.width, frame.height) == (800, 600)
                stamp = barcode.decode(frame.to_ndarray(format="gray"))
                assert stamp is not None and stamp.eye == eye
                stamps.append(stamp.counter)
        assert len(stamps) >= 10
        assert all(b > a for a, b in itertools.pairwise(stamps))
        counters.append(set(stamps))
    assert len(counters[0] & counters[1]) >= 10  # the same frame pairs in both eyes


def test_recording_controls_need_an_operator_and_refuse_bad_input(tmp_path):
    with console(tmp_path) as client:
        assert client.put("/api/recording", headers=SUP, json={"active": False}).status_code == 403
        assert (
            client.post("/api/recording/markers", headers=SUP, json={"label": "x"}).status_code
            == 403
        )
        assert (
            client.post("/api/recording/markers", headers=OP, json={"label": ""}).status_code == 422
        )
        assert client.put("/api/recording", headers=OP, json={"active": "no"}).status_code == 422
        assert client.put("/api/recording", headers=OP, json={"active": False}).status_code == 200
        r = client.post("/api/recording/markers", headers=OP, json={"label": "x"})
        assert r.status_code == 409 and r.json()["error"] == "conflict"
        assert (
            client.get("/api/recordings/rec-20260101-000000-001.mcap", headers=SUP).status_code
            == 404
        )
        assert client.get("/api/recordings/..%2Fevents.db", headers=SUP).status_code in (404, 422)
        assert client.get("/api/recordings", headers={}).status_code == 401
        urdf = client.get("/api/robot/urdf", headers=SUP)
        assert urdf.status_code == 200 and urdf.headers["content-type"].startswith(
            "application/xml"
        )
