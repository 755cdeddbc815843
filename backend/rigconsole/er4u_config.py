"""The ER-4u's Controller-USB: scaling, timing and homing settings (``[rig.arm.er4u]``).

Every default comes from HARDWARE.md §1.4-1.8: Intelitek's parameter files (K-INI: ``NoEnc90``,
``EncLimit``, homing ``Offset``, ``HomingSeq``, ``PCPeriod``, ``ManualBuffers``) and the third
party's reading of the USB protocol (SR ``PROTOCOL.md`` / ``VENDOR_DLL_PROTOCOL.md``). None of
it has been checked against a controller: ``rigconsole hw check-arm`` is how a site checks it.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

NMOTORS = 5  # the arm's motors: base, shoulder, elbow, wrist motor A (4), wrist motor B (5)


class _Frozen(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Er4uMotor(_Frozen):
    """One arm motor. counts = home_offset_counts + sign * counts_per_deg * (deg - deg_at_home),
    where deg is the joint angle (motors 1-3) or the wrist motor's angle (the differential:
    motor A = roll + pitch, motor B = roll - pitch) and deg_at_home that at the named home
    pose. Homing defines the count at the home switch (hardware/er4u_units.py)."""

    name: str
    counts_per_deg: Annotated[float, Field(gt=0)]  # |NoEnc90| / 90
    sign: Literal[-1, 1]  # sign of NoEnc90 *relative to this project's joint convention*
    home_offset_counts: int = 0  # the count at the home switch (ER4Ax*.ini [Homing] Offset)
    enc_min_counts: int  # EncLimit_1..2: soft range of the motor's counts
    enc_max_counts: int
    home_search_dir: Literal[-1, 1] = 1  # which way the homing search runs (unverified)
    home_speed_counts_s: Annotated[float, Field(gt=0, le=10000)] = 800.0
    home_bit: Annotated[int, Field(ge=0, le=7)]  # reply byte 5: bit N = axis N


class Er4uGripper(_Frozen):
    """Motor 6: RangeEnc = 5000 counts for RangeMM = 70 (K-INI [Gripper])."""

    counts_per_mm: Annotated[float, Field(gt=0)] = 5000.0 / 70.0
    closed_counts: int = 0  # the count with the fingers closed (after homing)
    enc_min_counts: int = -200
    enc_max_counts: int = 6000
    home_speed_counts_s: Annotated[float, Field(gt=0)] = 1500.0
    # homing closes the fingers until the position error exceeds this (the fingers meet)
    stall_error_counts: Annotated[int, Field(gt=0)] = 150


def _default_motors() -> list[Er4uMotor]:
    return [
        Er4uMotor(name="base", counts_per_deg=12770 / 90, sign=-1, home_offset_counts=0,
                  enc_min_counts=-25000, enc_max_counts=20000, home_bit=0),
        Er4uMotor(name="shoulder", counts_per_deg=10216 / 90, sign=-1, home_offset_counts=-190,
                  enc_min_counts=-18000, enc_max_counts=1500, home_bit=1),
        Er4uMotor(name="elbow", counts_per_deg=10216 / 90, sign=1, home_offset_counts=45,
                  enc_min_counts=-25000, enc_max_counts=20000, home_bit=2),
        Er4uMotor(name="wrist_a", counts_per_deg=2511 / 90, sign=1, home_offset_counts=850,
                  enc_min_counts=-15000, enc_max_counts=15000, home_bit=3),
        Er4uMotor(name="wrist_b", counts_per_deg=2511 / 90, sign=1, home_offset_counts=-690,
                  enc_min_counts=-1_000_000, enc_max_counts=1_000_000, home_bit=4),
    ]  # fmt: skip


class Er4uConfig(_Frozen):
    usb_vid: int = 0x09F1
    usb_pid: int = 0x0007
    # host period told to the controller at connect (parameter 8); the servo loop runs at it
    pc_period_ms: Annotated[float, Field(ge=5, le=50)] = 16.0
    # setpoint messages kept queued in the controller while streaming (ManualBuffers)
    manual_buffers: Annotated[int, Field(ge=1, le=45)] = 4
    usb_timeout_ms: Annotated[int, Field(ge=10, le=5000)] = 250
    # the reply's per-axis position error beyond this (counts) latches a fault
    position_error_limit_counts: Annotated[int, Field(gt=0)] = 1200
    # motors in homing order, 1-based as ROB_4u.INI [HomingSeq] (6 = the gripper)
    homing_order: list[Annotated[int, Field(ge=1, le=6)]] = [2, 3, 5, 4, 1, 6]
    homing_deadline_s: Annotated[float, Field(gt=0, le=300)] = 40.0  # per axis
    # a connect waits at most this for the controller's queue to drain (5 x 25 ms x 10)
    drain_timeout_s: Annotated[float, Field(gt=0, le=30)] = 1.25
    motors: list[Er4uMotor] = Field(default_factory=_default_motors)
    gripper: Er4uGripper = Er4uGripper()

    @model_validator(mode="after")
    def _consistent(self) -> Er4uConfig:
        if len(self.motors) != NMOTORS:
            raise ValueError(f"er4u.motors needs {NMOTORS} entries, got {len(self.motors)}")
        if sorted(self.homing_order) != [1, 2, 3, 4, 5, 6]:
            raise ValueError("er4u.homing_order must name motors 1..6 once each")
        bits = [m.home_bit for m in self.motors]
        if len(set(bits)) != len(bits):
            raise ValueError("er4u.motors: two motors share a home_bit")
        return self

    @property
    def pc_period_s(self) -> float:
        return self.pc_period_ms / 1000.0


class ArmDeviceConfig(_Frozen):
    """``[rig.arm]``: ``sim`` (SimArm), ``er4u_usb`` (the native Controller-USB driver; with
    ``emulate = true`` against the byte-level emulator in sim/), ``usbc_dll`` (Windows, the
    vendor's USBC.dll through the USNA RobotDll.dll flat API)."""

    driver: Literal["sim", "er4u_usb", "usbc_dll"] = "sim"
    emulate: bool = False
    er4u: Er4uConfig = Er4uConfig()
    dll_path: str = "RobotDll.dll"

    @model_validator(mode="after")
    def _emulate_only_usb(self) -> ArmDeviceConfig:
        if self.emulate and self.driver != "er4u_usb":
            raise ValueError("rig.arm.emulate = true needs driver = 'er4u_usb'")
        return self

    @property
    def simulated(self) -> bool:
        return self.driver == "sim" or self.emulate
