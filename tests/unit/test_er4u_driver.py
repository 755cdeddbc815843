"""The native Controller-USB driver, byte for byte against the emulator (manual clock): connect
does not energise, initialize turns control on without a jump, homing runs axis by axis in the
configured order with a deadline per axis, the setpoint stream is paced by the echoed id, stop
clears the controller's queue and holds, and every fault latches until a new initialize."""

from __future__ import annotations

import numpy as np
import pytest

from rigconsole.hardware import er4u_wire as w
from rigconsole.hardware.er4u_link import LinkTimeout
from rigconsole.hardware.errors import ArmFault, NotReady
from support.er4u import ER4U, HOME, PERIOD_S, homed_rig, make_rig

DEG = np.pi / 180


def test_connect_does_not_energise_and_reads_power_up_counts() -> None:
    rig = make_rig()
    true_before = rig.emu.true_counts()
    rig.arm.connect()
    assert rig.emu.control_mask == 0
    motor_cmds = rig.commands(w.MOTORS)
    assert motor_cmds and all(m.arg16 == 0 for m in motor_cmds)  # motors off, never on
    assert [m.command for m in list(rig.emu.messages)[:4]] == [
        w.RESET,
        w.MODE,
        w.CONTROL_OFF,
        w.MOTORS,
    ]
    pc = rig.commands(w.SET_PARAM)
    assert [(m.arg16, m.arg32) for m in pc] == [(w.PARAM_PC_PERIOD, 16)]
    assert rig.arm.raw_counts()[:6] == [0] * 6  # relative encoders: 0 at power-up
    assert not rig.arm.initialized and not rig.arm.homed
    rig.settle(1.0)
    assert rig.emu.true_counts() == true_before  # nothing moved


def test_initialize_turns_control_on_and_holds_where_the_arm_stands() -> None:
    rig = make_rig()
    rig.arm.connect()
    true_before = np.array(rig.emu.true_counts()[:6])
    rig.arm.initialize()
    assert rig.arm.initialized and not rig.arm.homed
    assert rig.emu.control_mask == w.MASK_ROBOT
    assert rig.commands(w.MOTORS)[-1].arg16 == 1
    rig.settle(1.0)
    assert np.max(np.abs(np.array(rig.emu.true_counts()[:6]) - true_before)) < 1.0


def test_homing_runs_axis_by_axis_in_the_configured_order_and_ends_at_the_home_pose() -> None:
    rig = homed_rig()
    order = [m.mask for m in rig.commands(w.SET_POSITION)]
    assert order == [1 << (motor - 1) for motor in ER4U.homing_order]
    assert rig.arm.homed
    q = rig.arm.read_joints()
    assert np.max(np.abs(q - HOME)) < 0.5 * DEG
    true_q = rig.arm.scaling.q_from_counts(np.array(rig.emu.true_counts()[:5]))
    assert np.max(np.abs(true_q - q)) < 0.5 * DEG  # the counts now tell the truth
    assert rig.arm.read_gripper() == pytest.approx(0.0, abs=0.001)  # closed on the stop


def test_homing_gives_up_on_an_axis_without_a_switch_at_its_deadline() -> None:
    er4u = ER4U.model_copy(update={"homing_deadline_s": 5.0})  # short of the mechanical stop
    rig = make_rig(er4u=er4u)
    rig.emu.axes[2].switch_lo = np.inf  # the elbow's switch never closes
    rig.arm.connect()
    rig.arm.initialize()
    t0 = rig.clock.now()
    with pytest.raises(ArmFault) as info:
        rig.arm.home()
    assert info.value.fault == "homing_timeout"
    assert "axis 3" in str(info.value)
    homed_first = [m.mask for m in rig.commands(w.SET_POSITION)]
    assert homed_first == [1 << 1]  # the shoulder (first in order) was homed, then the elbow
    elapsed = rig.clock.now() - t0
    assert 5.0 < elapsed < 3 * 5.0
    assert rig.emu.control_mask == 0 and not rig.arm.homed and not rig.arm.initialized


def test_the_setpoint_stream_keeps_only_manual_buffers_queued() -> None:
    rig = homed_rig()
    for _ in range(30):  # a burst faster than the controller plays
        rig.arm.send_setpoint(HOME)
        assert rig.emu.queued() <= ER4U.manual_buffers
    assert rig.arm.skipped_setpoints > 0
    rig.stream(HOME, 20)  # at the controller's period the queue stays short
    assert rig.emu.queued() <= 2


def test_a_streamed_move_reaches_its_target_and_the_gripper_its_opening() -> None:
    rig = homed_rig()
    target = HOME + np.array([5, -3, 4, 6, 10]) * DEG
    rig.arm.set_gripper(0.030)
    q = HOME.copy()
    for _ in range(200):  # ramp at 10 deg/s
        q = q + np.clip(target - q, -0.16 * DEG, 0.16 * DEG)
        rig.stream(q, 1)
    rig.stream(target, 40)
    assert np.max(np.abs(rig.arm.read_joints() - target)) < 0.05 * DEG
    assert rig.arm.read_gripper() == pytest.approx(0.030, abs=0.0005)


def test_stop_mid_move_clears_the_controllers_queue_and_holds() -> None:
    rig = homed_rig()
    q = HOME.copy()
    for _ in range(60):
        q = q + np.array([0.3, 0, 0, 0, 0]) * DEG
        rig.stream(q, 1)
        rig.arm.send_setpoint(q)  # two per period: the queue is kept full
    assert rig.emu.queued() > 0
    queued_before = [sp[:5] for _, sp in rig.emu.queue]
    rig.arm.stop()
    hold = tuple(rig.arm.last_status().counts[:5])  # type: ignore[union-attr]
    # what is left queued is at most the hold at the measured counts, none of the move
    assert [sp[:5] for _, sp in rig.emu.queue] in ([], [hold])
    assert queued_before[-1] != hold
    assert rig.commands(w.CLEAR)
    held = rig.arm.read_joints()
    rig.settle(0.5)
    assert np.max(np.abs(rig.arm.read_joints() - held)) < 0.2 * DEG
    assert held[0] < q[0] - 0.5 * DEG  # it did not run out the queued setpoints


def _fault_after(rig, inject) -> ArmFault:  # type: ignore[no-untyped-def]
    inject()
    with pytest.raises(ArmFault) as info:
        for _ in range(200):
            rig.stream(HOME, 1)
            rig.arm.read_joints()
    return info.value


@pytest.mark.parametrize(
    ("fault", "inject"),
    [
        ("emergency", lambda rig: rig.emu.set_emergency(True)),
        ("impact", lambda rig: rig.emu.inject_impact(1)),
        ("usb_timeout", lambda rig: setattr(rig.emu, "silent", True)),
        ("usb_disconnected", lambda rig: rig.emu.unplug()),
    ],
)
def test_each_fault_latches_stops_the_arm_and_needs_a_new_initialize(fault, inject) -> None:  # type: ignore[no-untyped-def]
    rig = homed_rig()
    got = _fault_after(rig, lambda: inject(rig))
    assert got.fault == fault
    assert rig.arm.fault is got and not rig.arm.initialized and not rig.arm.homed
    assert rig.emu.control_mask == 0  # control is off: the arm is stopped
    with pytest.raises(ArmFault):  # latched: it answers every command
        rig.arm.send_setpoint(HOME)
    with pytest.raises(ArmFault):
        rig.arm.set_gripper(0.01)
    rig.emu.set_emergency(False)
    rig.emu.silent = False
    rig.emu.replug()
    rig.arm.initialize()  # a new initialize clears it (and reconnects after a USB fault)
    assert rig.arm.fault is None and rig.arm.initialized
    assert rig.arm.homed is (fault in ("emergency", "impact"))  # a lost link needs homing


def test_a_jammed_motor_latches_a_position_error() -> None:
    rig = homed_rig()
    rig.emu.jam(0)
    q = HOME.copy()
    with pytest.raises(ArmFault) as info:
        for _ in range(400):
            q = q + np.array([0.5, 0, 0, 0, 0]) * DEG
            rig.stream(q, 1)
    assert info.value.fault == "position_error" and "axis 1" in str(info.value)
    assert rig.emu.control_mask == 0


def test_initialize_refuses_while_the_emergency_stop_is_pressed() -> None:
    rig = homed_rig()
    rig.emu.set_emergency(True)
    with pytest.raises(ArmFault) as info:
        rig.arm.initialize()
    assert info.value.fault == "emergency"
    assert rig.emu.control_mask == 0


def test_a_fault_is_seen_while_the_arm_is_idle_and_not_homed() -> None:
    rig = make_rig()
    rig.arm.connect()
    rig.arm.initialize()
    rig.emu.set_emergency(True)
    with pytest.raises(ArmFault):
        rig.settle(0.1)  # read_joints polls the controller every period
    assert rig.arm.fault is not None and rig.arm.fault.fault == "emergency"


def test_setpoints_are_refused_before_initialize() -> None:
    rig = make_rig()
    rig.arm.connect()
    with pytest.raises(NotReady):
        rig.arm.send_setpoint(HOME)


def test_the_emulator_answers_malformed_messages_with_silence_and_counts_them() -> None:
    rig = make_rig()
    link = rig.arm._open_link()
    link.write(b"\x01" * 63, 100)
    with pytest.raises(LinkTimeout):
        link.read(64, 100)
    bad = bytearray(w.OutMessage(1, w.NOOP).encode())
    bad[4] = ord("~")  # no such command
    link.write(bytes(bad), 100)
    with pytest.raises(LinkTimeout):
        link.read(64, 100)
    link.write(w.OutMessage(2, w.NOOP).encode(), 100)
    link.write(w.OutMessage(3, w.NOOP).encode(), 100)  # lock-step broken: no read between
    assert rig.emu.protocol_errors == 3
    assert w.InMessage.decode(link.read(64, 100)).echo_id == 3


def test_wire_messages_round_trip_with_signed_24_bit_counts() -> None:
    sp = (-5, 7, 0, 123456, -123456, 5000, 0, 1)
    out = w.OutMessage(9, w.NOOP, 0x3F, 1, -2, sp)
    data = out.encode()
    assert len(data) == 64 and data[0] == 9 and data[4] == 0x0D and data[5] == 0x3F
    assert w.OutMessage.decode(data) == out
    inm = w.InMessage(
        9, 0x0D, True, 0b10101, 3, (1, 2, 3, 4), 77, sp, (-40, 40, 0, 0, 0, 0, 0, 0), 2
    )
    back = w.InMessage.decode(inm.encode())
    assert back == inm
    raw = inm.encode()
    assert raw[19] | raw[20] << 8 | raw[21] << 16 == 0x7FFFFF - 5  # count = raw - 0x7FFFFF
    assert w.ids_in_flight(3, 254) == 4 and w.next_id(255) == 1


def test_homing_search_time_is_paced_by_the_controllers_period() -> None:
    rig = make_rig()
    rig.arm.connect()
    rig.arm.initialize()
    n_before = len(rig.emu.messages)
    t0 = rig.clock.now()
    rig.arm.home()
    noops = sum(1 for m in list(rig.emu.messages)[n_before:] if m.command == w.NOOP)
    assert noops * PERIOD_S == pytest.approx(rig.clock.now() - t0, rel=0.2)
