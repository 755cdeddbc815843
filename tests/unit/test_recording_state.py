"""The recorder's state encoder: at rest it writes one record every ``REST_PERIOD_S`` (only the
tick and the clock change), and any change is written on the tick it appears."""

from __future__ import annotations

import dataclasses

import numpy as np

from rigconsole.config import load_config
from rigconsole.control.commands import Mode, ServoStatus
from rigconsole.control.loop import LoopSnapshot
from rigconsole.core.state import CoreState, DeviceState
from rigconsole.recording import channels as ch
from rigconsole.recording.state import REST_PERIOD_S, StateEncoder
from rigconsole.recording.urdf import console_tree

CFG = load_config()
NAMES = [j.name for j in CFG.arm.joints]


def _state(tick: int, q: np.ndarray) -> CoreState:
    loop = LoopSnapshot(
        t_s=tick * 0.01, tick=tick, setpoint_q_rad=q, setpoint_qd_rad_s=np.zeros(5),
        measured_q_rad=q, status=ServoStatus.IDLE, mode=Mode.JOINT, speed_level=1,
        speed_fraction=0.5, command_source=None, command_seq=None,
    )  # fmt: skip
    dev = DeviceState((0.0, 0.0), 1.0, None, 0)
    return CoreState(
        pid=1, started_s=0.0, phase="idle", loop=loop, initialized=True, homed=True, busy=None,
        operation_error=None, gripper_m=0.02, command_id=0, scan_hold=None, plan=None, ptu=dev,
        ptu_limits_rad=(-1.0, 1.0, -1.0, 1.0), ranges=dev, guard=None, world_version=0,
        world_points=0, timing={}, web_link_ok=True, scheduling="", sim=None,
    )  # fmt: skip


def _servo_ticks(encoder: StateEncoder, states: list[CoreState]) -> list[int]:
    out = []
    for s in states:
        for topic, _, _ in encoder.encode(s):
            if topic == ch.SERVO.topic:
                out.append(s.loop.tick)
    return out


def test_at_rest_one_record_per_rest_period_and_every_change_on_its_tick() -> None:
    enc = StateEncoder(console_tree(CFG), NAMES, tf_period_s=0.1,
                       distances_m=lambda v: [0.5 for _ in v], mono_to_unix_s=0.0)  # fmt: skip
    q = np.array(CFG.arm.named_poses["home"], dtype=np.float64)
    rest = [_state(t, q) for t in range(0, 200, 10)]  # published every 0.1 s for 2 s
    ticks = _servo_ticks(enc, rest)
    period_ticks = round(REST_PERIOD_S / 0.01)
    assert ticks == list(range(0, 200, period_ticks))
    moved = q + np.array([0.001, 0, 0, 0, 0])
    assert _servo_ticks(enc, [_state(201, moved)]) == [201]  # a change: at once
    assert _servo_ticks(enc, [_state(202, moved + 0.001)]) == [202]
    fault = dataclasses.replace(_state(203, moved + 0.001), ptu=DeviceState((0, 0), 1, "lost", 1))
    assert _servo_ticks(enc, [fault]) == [203]
