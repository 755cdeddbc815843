"""The vendor-DLL driver (``driver = "usbc_dll"``) against a fake RobotDll.dll with the same
function signatures: every call is checked against the declared ctypes argument types, the
sequences (initialize, control on, home) run in the vendor's order, setpoints go out as
one-point vectors only when the last move is done, and errors latch (300 = emergency)."""

from __future__ import annotations

import ctypes
import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from rigconsole.clock import ManualClock
from rigconsole.config import load_config
from rigconsole.hardware.errors import ArmFault, DeviceError
from rigconsole.hardware.usbc_dll import (
    SIGNATURES,
    UsbcDllArm,
    bind,
    load_robot_dll,
    q_from_bsepr_mdeg,
    usna_pitch_deg,
)
from rigconsole.kinematics.arm import ArmKinematics

CFG = load_config()
HOME = np.array(CFG.arm.named_poses["home"])
# the USNA toolbox's home BSEPR in degrees (HARDWARE.md §1.2: SR ER4U_MODEL.md), the shoulder
# as the DLL reports it (the toolbox flips its sign)
USNA_HOME_DEG = (0.0, -120.28, -95.02, -88.81, 0.0)


class FakeRobotDll:
    """Each exported function checks its arguments against the argtypes the driver declared."""

    def __init__(self) -> None:
        self.calls: list[str] = []
        self.error = 0
        self.init_polls = self.home_polls = 3
        self.moving_polls = 0
        self.bsepr_mdeg = [v * 1000.0 for v in USNA_HOME_DEG]
        self.vectors: list[tuple[int, ...]] = []
        self.jaw_mm = 0
        impl: dict[str, Callable[..., int]] = {
            "RInitialize": lambda: 1,
            "RIsInitDone": lambda: self._countdown("init_polls"),
            "RControl": lambda axis, on: 1,
            "RHome": lambda axis: 1,
            "RIsHomeDone": lambda: self._countdown("home_polls"),
            "RGetBSEPR": self._get_bsepr,
            "RDefineVector": lambda name, n: 1,
            "RAddToVecXYZPR": lambda name, i, x, y, z, p, r, absolute: self._add(x, y, z, p, r),
            "RMoveJoint": self._move,
            "RIsMotionDone": lambda: self._countdown("moving_polls"),
            "RSetSpeed": lambda pct: 1,
            "RGripMetric": self._grip,
            "RGetJaw": lambda: self.jaw_mm,  # millimetres (assumed, as RGripMetric)
            "RIsError": lambda: self.error,
        }
        for name, fn in impl.items():
            setattr(self, name, self._typed(name, fn))

    def _typed(self, name: str, fn: Callable[..., int]) -> Any:
        def call(*args: Any) -> int:
            declared = call.argtypes  # type: ignore[attr-defined]
            assert len(args) == len(declared), f"{name}: {len(args)} args, declared {declared}"
            for arg, argtype in zip(args, declared, strict=True):
                argtype.from_param(arg)  # raises on a wrong type
            self.calls.append(name)
            return fn(*args)

        call.argtypes, call.restype = None, None  # type: ignore[attr-defined]
        return call

    def _countdown(self, attr: str) -> int:
        left = getattr(self, attr)
        setattr(self, attr, max(0, left - 1))
        return 1 if left == 0 else 0

    def _get_bsepr(self, *cells: Any) -> int:
        for cell, v in zip(cells, self.bsepr_mdeg, strict=True):
            cell.contents.value = v
        return 1

    def _add(self, *xyzpr: int) -> int:
        self.vectors.append(tuple(xyzpr))
        return 1

    def _move(self, name: bytes, index: int) -> int:
        self.moving_polls = 2
        return 1

    def _grip(self, mm: int) -> int:
        self.jaw_mm = mm
        return 1


def _arm() -> tuple[UsbcDllArm, FakeRobotDll]:
    fake = FakeRobotDll()
    return UsbcDllArm(CFG.arm, bind(fake), ManualClock()), fake


def test_bind_declares_every_function_of_the_flat_api() -> None:
    fake = bind(FakeRobotDll())
    for name, (argtypes, restype) in SIGNATURES.items():
        assert getattr(fake, name).argtypes == argtypes
        assert getattr(fake, name).restype is restype


def test_initialize_then_home_in_the_vendor_order() -> None:
    arm, fake = _arm()
    arm.initialize()
    assert arm.initialized and not arm.homed
    assert fake.calls[0] == "RInitialize" and "RControl" in fake.calls
    assert fake.calls.index("RControl") > max(
        i for i, c in enumerate(fake.calls) if c == "RIsInitDone"
    )
    arm.home()
    assert arm.homed and fake.calls.count("RIsHomeDone") == 4


def test_the_dll_home_pose_reads_as_this_projects_home_pose() -> None:
    arm, _ = _arm()
    assert np.max(np.abs(arm.read_joints() - HOME)) < math.radians(0.2)


def test_a_setpoint_goes_out_as_a_vector_only_when_the_last_move_is_done() -> None:
    arm, fake = _arm()
    arm.initialize()
    arm.home()
    q = HOME + np.radians([5, 0, 0, 0, 10])
    arm.send_setpoint(q)
    assert len(fake.vectors) == 1
    x, y, z, p, r = fake.vectors[0]
    tcp_um = ArmKinematics(CFG.arm).tcp_m(q) * 1e6
    assert np.allclose((x, y, z), tcp_um, atol=1)
    assert p == round(usna_pitch_deg(q) * 1000) and r == (10 * 1000)
    arm.send_setpoint(q + 0.01)  # the move runs: it waits
    assert len(fake.vectors) == 1
    for _ in range(3):
        arm.send_setpoint(q + 0.01)
    assert len(fake.vectors) == 2


def test_the_usna_home_pitch_is_the_toolbox_home_pitch() -> None:
    assert usna_pitch_deg(HOME) == pytest.approx(math.degrees(-1.10912), abs=0.2)


def test_an_emergency_latches_and_turns_control_off() -> None:
    arm, fake = _arm()
    arm.initialize()
    arm.home()
    fake.error = 300
    with pytest.raises(ArmFault) as info:
        arm.send_setpoint(HOME)
    assert info.value.fault == "emergency" and arm.fault is info.value
    assert not arm.initialized and not arm.homed and fake.calls[-1] == "RControl"
    fake.error = 0
    with pytest.raises(ArmFault):
        arm.set_gripper(0.02)
    arm.initialize()
    assert arm.fault is None and arm.homed


def test_the_gripper_in_millimetres() -> None:
    arm, fake = _arm()
    assert arm.set_gripper(0.0304) == pytest.approx(0.030)
    assert fake.jaw_mm == 30 and arm.read_gripper() == pytest.approx(0.030)


def test_bsepr_conversion_flips_elbow_and_offsets_pitch() -> None:
    q = q_from_bsepr_mdeg([1000.0, 2000.0, 3000.0, -90000.0, 4000.0])
    assert np.allclose(np.degrees(q), [1, 2, -3, 0, 4])


def test_the_dll_path_refuses_off_windows() -> None:
    with pytest.raises(DeviceError, match="Windows"):
        load_robot_dll("RobotDll.dll")


def test_the_fake_refuses_a_wrongly_typed_call() -> None:
    fake = bind(FakeRobotDll())
    with pytest.raises(TypeError):
        fake.RGripMetric(1.5)
    with pytest.raises(AssertionError):
        fake.RControl(ctypes.c_char(b"A"))
