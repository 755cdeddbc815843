"""The pieces the scenario API stands on: a world swapped whole while queried, a time scale
changed without a jump in simulated time, a camera pair that can be lost, a pty that can be
unplugged, a controller fault, and the truth recomputed when the world changes."""

from __future__ import annotations

import os

import numpy as np
import pytest

from rigconsole import clock as clock_module
from rigconsole.clock import MonotonicClock, ScaledClock
from rigconsole.config import Primitive, WorldConfig, load_config
from rigconsole.hardware.errors import DeviceError
from rigconsole.kinematics.head import pose_base_head
from rigconsole.sim.arm import SimArm
from rigconsole.sim.cameras import CameraFaults, SimStereoCamera
from rigconsole.sim.pty_bridge import PtyBridge
from rigconsole.sim.rig import SimRig
from rigconsole.sim.world import SimWorld

FLOOR = Primitive(kind="plane", name="floor", centre_m=(0.0, 0.0, 0.0), normal=(0.0, 0.0, 1.0))
BALL = Primitive(kind="sphere", name="ball", centre_m=(1.0, 0.0, 0.5), radius_m=0.1)


def test_a_replaced_world_answers_queries_with_the_new_primitives() -> None:
    world = SimWorld(WorldConfig(primitives=[FLOOR]))
    ray = (np.array([[0.0, 0.0, 0.5]]), np.array([[1.0, 0.0, 0.0]]))
    assert np.isinf(world.raycast(*ray, 5.0)[0])
    world.replace(WorldConfig(primitives=[FLOOR, BALL]))
    assert world.version == 1 and world.names == ["floor", "ball"]
    assert world.raycast(*ray, 5.0)[0] == pytest.approx(0.9)
    _, index = world.raycast(*ray, 5.0, return_index=True)
    assert index[0] == 1


def test_a_refused_world_leaves_the_old_one_in_place() -> None:
    world = SimWorld(WorldConfig(primitives=[FLOOR, BALL]))
    flat = Primitive(kind="box", name="flat", half_extents_m=(0.1, 0.0, 0.1))
    with pytest.raises(ValueError):
        world.replace(WorldConfig(primitives=[flat]))
    assert world.version == 0 and world.names == ["floor", "ball"]


def test_changing_the_time_scale_keeps_simulated_time_continuous(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    real = [100.0]
    monkeypatch.setattr(clock_module.time, "monotonic", lambda: real[0])
    clock = ScaledClock(10.0)
    real[0] += 2.0
    assert clock.now() == pytest.approx(20.0)
    clock.set_scale(100.0)
    assert clock.now() == pytest.approx(20.0)  # no jump at the change
    real[0] += 1.0
    assert clock.now() == pytest.approx(120.0)
    with pytest.raises(ValueError):
        clock.set_scale(0.0)


def test_a_lost_camera_pair_delivers_no_signal_frames_until_it_is_back() -> None:
    cfg = load_config()
    sim = SimRig(cfg, MonotonicClock())
    q = np.array(cfg.arm.named_poses["scan"])
    faults = CameraFaults()

    def head_pose() -> tuple[np.ndarray, np.ndarray]:
        return pose_base_head(sim.kin, q, 0.0, 0.0, cfg.arm.ptu_mount), q

    cam = SimStereoCamera(
        sim.world,
        sim.capsules,
        head_pose,
        baseline_m=0.063,
        hfov_deg=63,
        rate_hz=1000,
        render_max_rate_hz=1000,
        faults=faults,
    )
    try:
        seen = cam.read(160, 120)
        assert seen.signal is True
        faults.lost = True
        lost = cam.read(160, 120)
        assert lost.signal is False and lost.left.shape == (120, 160, 3)
        # the world changes meanwhile: the renderer takes the new one (a box right ahead)
        box = Primitive(
            kind="box", name="box", centre_m=(0.45, 0.0, 0.6), half_extents_m=(0.02, 0.3, 0.3)
        )
        sim.world.replace(WorldConfig(primitives=[*cfg.sim.world.primitives, box]))
        faults.lost = False
        back = cam.read(160, 120)
        assert back.signal is True
        rendered = cam._render(head_pose()[0], (160, 120))
        assert not np.array_equal(rendered[0], seen.left)
    finally:
        cam.close()
        sim.close()


def test_an_unplugged_pty_is_gone_and_a_replugged_one_answers() -> None:
    class Echo:
        def receive(self, data: bytes) -> bytes:
            return data.upper()

    bridge = PtyBridge(Echo(), name="echo")
    try:
        bridge.unplug()
        assert not bridge.plugged
        bridge.replug()
        assert bridge.plugged and bridge.port
        fd = os.open(bridge.port, os.O_RDWR | os.O_NOCTTY)
        try:
            os.write(fd, b"ping")
            got = b""
            import select

            while len(got) < 4 and select.select([fd], [], [], 2.0)[0]:
                got += os.read(fd, 16)
            assert got == b"PING"
        finally:
            os.close(fd)
    finally:
        bridge.close()


def test_an_arm_controller_fault_refuses_setpoints_until_cleared() -> None:
    cfg = load_config()
    arm = SimArm(cfg.arm, MonotonicClock())
    arm.inject_fault("overcurrent")
    with pytest.raises(DeviceError, match="overcurrent"):
        arm.send_setpoint(np.zeros(5))
    with pytest.raises(DeviceError):
        arm.initialize()
    assert arm.read_joints().shape == (5,)  # the encoders still read
    arm.inject_fault(None)
    arm.send_setpoint(np.zeros(5))
    arm.power_on()
    assert not arm.initialized and not arm.homed and arm.fault is None


def test_the_true_clearance_is_recomputed_when_the_world_changes() -> None:
    cfg = load_config()
    sim = SimRig(cfg, MonotonicClock())
    try:
        q = np.array(cfg.arm.named_poses["scan"])
        sim.observe(q)
        before = sim.truth()["true_clearance_m"]
        tcp = sim.kin.tcp_m(q)
        ball = Primitive(
            kind="sphere", name="ball", centre_m=tuple(float(v) for v in tcp), radius_m=0.02
        )
        sim.world.replace(WorldConfig(primitives=[*cfg.sim.world.primitives, ball]))
        sim.observe(q)  # the same joints: only the world moved
        assert sim.truth()["true_clearance_m"] < 0.0 < before
        assert sim.truth()["contacts"] == 1
    finally:
        sim.close()
