"""The servo thread alone writes the servo state: homing can never be followed by a setpoint
from before it (the old race: a tick between ``arm.home()`` and the resync sent the pre-homing
setpoint, and the arm drove back up to ~1 rad towards where it was)."""

from __future__ import annotations

import threading
from collections.abc import Callable

import numpy as np

from rigconsole.clock import ManualClock
from rigconsole.config import load_config
from rigconsole.control.commands import Mode
from rigconsole.control.loop import ServoLoop
from rigconsole.kinematics.arm import ArmKinematics
from rigconsole.sim.arm import SimArm

CFG = load_config()
HOME = np.array(CFG.arm.named_poses["home"])
DT = 1.0 / CFG.servo.rate_hz


class SteppedClock(ManualClock):
    """A manual clock whose ``sleep`` blocks until the test has advanced time that far, so a
    device sequence (homing) spans the loop's ticks as it does on the rig."""

    def __init__(self) -> None:
        super().__init__()
        self._moved = threading.Condition()

    def advance(self, duration_s: float) -> None:
        super().advance(duration_s)
        with self._moved:
            self._moved.notify_all()

    def sleep(self, duration_s: float) -> None:
        end = self.now() + duration_s
        with self._moved:
            assert self._moved.wait_for(lambda: self.now() >= end - 1e-9, timeout=30)


class RecordingArm(SimArm):
    """The simulated arm, keeping every setpoint the loop sent."""

    sent: list[np.ndarray]

    def send_setpoint(self, q_rad: np.ndarray) -> np.ndarray:
        self.sent.append(np.array(q_rad))
        return super().send_setpoint(q_rad)


def _ticking(loop: ServoLoop, clock: SteppedClock, sequence: Callable[[], None]) -> None:
    """Run a blocking device sequence in a thread while the loop ticks in simulated time."""
    worker = threading.Thread(target=sequence)
    worker.start()
    while worker.is_alive():
        clock.advance(DT)
        loop.tick()
        worker.join(0.001)


def test_homing_never_sends_a_setpoint_from_before_homing() -> None:
    clock = SteppedClock()
    arm = RecordingArm(CFG.arm, clock)
    arm.sent = []
    loop = ServoLoop(CFG.arm, CFG.servo, arm, ArmKinematics(CFG.arm), clock)
    _ticking(loop, clock, arm.initialize)
    _ticking(loop, clock, arm.home)
    # drive the base away from home for a second
    loop.command_velocity(Mode.JOINT, (1.0, 0.0, 0.0, 0.0, 0.0), hold_s=1.0, source="test")
    for _ in range(int(1.5 / DT)):
        clock.advance(DT)
        loop.tick()
    away = arm.read_joints()
    assert abs(away[0] - HOME[0]) > 0.1
    # home again, the way the product does: stop, then the controller's sequence; nothing
    # else re-synchronises the loop
    loop.command_stop("home")
    _ticking(loop, clock, arm.home)
    arm.sent.clear()
    for _ in range(int(2.0 / DT)):
        clock.advance(DT)
        loop.tick()
    sent = np.array(arm.sent)
    assert len(sent) > 0
    assert float(np.max(np.abs(sent - HOME))) < 1e-9  # only the homed pose was ever sent
    assert float(np.max(np.abs(arm.read_joints() - HOME))) < 1e-9
    assert np.allclose(loop.snapshot().setpoint_q_rad, HOME)
