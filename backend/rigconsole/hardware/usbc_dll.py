"""The Windows vendor path (``[rig.arm] driver = "usbc_dll"``): Intelitek's USBC.dll through the
USNA ``RobotDll.dll`` flat C API (HARDWARE.md §1.8, K-DLL), with ctypes, behind ``ArmDevice``.

Pick it when the site has a working SCORBASE/RoboCell install on Windows (USBC.dll and its
kernel driver) and wants the vendor's own homing, limits and planner; pick ``er4u_usb`` on
Linux, or to stream setpoints at the servo rate. The vendor API has no setpoint stream (a new
target while a move runs is refused, SR ``ER4U_MODEL.md``), so this driver is a point-to-point
follower: when the last move is done it sends the newest setpoint as a one-point vector
(``RAddToVecXYZPR`` + ``RMoveJoint``), and ``stop`` cannot clear a running move (the e-stop can).

Unverified (nothing here has met the DLL): the argument types below (the USNA toolbox passes
doubles to ``RGetBSEPR``; the header's types were not read), the joint convention mapping
(the toolbox flips the shoulder's sign; this project's q = (B, S, -E, -P - 90°, R) in the
DLL's 1/1000° BSEPR is derived from the two home poses, HARDWARE.md §1.2), and error 300 =
emergency (Kutzer's error list).
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import sys
import threading
from typing import Any

import numpy as np

from rigconsole.clock import Clock
from rigconsole.config import ArmConfig
from rigconsole.hardware.errors import ArmFault, DeviceError, NotReady
from rigconsole.hardware.protocols import F64
from rigconsole.kinematics.arm import ArmKinematics

ERROR_EMERGENCY = 300
_VECTOR = b"RCNSL"
_MDEG = 1000.0
_P = ctypes.POINTER

SIGNATURES: dict[str, tuple[list[Any], Any]] = {
    "RInitialize": ([], ctypes.c_int),
    "RIsInitDone": ([], ctypes.c_int),
    "RControl": ([ctypes.c_char, ctypes.c_int], ctypes.c_int),
    "RHome": ([ctypes.c_char], ctypes.c_int),
    "RIsHomeDone": ([], ctypes.c_int),
    "RGetBSEPR": ([_P(ctypes.c_double)] * 5, ctypes.c_int),
    "RDefineVector": ([ctypes.c_char_p, ctypes.c_int], ctypes.c_int),
    "RAddToVecXYZPR": (
        [ctypes.c_char_p, ctypes.c_int] + [ctypes.c_long] * 5 + [ctypes.c_int],
        ctypes.c_int,
    ),
    "RMoveJoint": ([ctypes.c_char_p, ctypes.c_int], ctypes.c_int),
    "RIsMotionDone": ([], ctypes.c_int),
    "RSetSpeed": ([ctypes.c_int], ctypes.c_int),
    "RGripMetric": ([ctypes.c_int], ctypes.c_int),
    "RGetJaw": ([], ctypes.c_int),
    "RIsError": ([], ctypes.c_int),
}


def load_robot_dll(path: str) -> Any:
    if sys.platform != "win32":
        raise DeviceError("arm", "driver 'usbc_dll' needs Windows (USBC.dll); use 'er4u_usb'")
    lib = ctypes.WinDLL(path)  # type: ignore[attr-defined,unused-ignore]
    return bind(lib)


def bind(lib: Any) -> Any:
    """Declare every function's argument and return types (a real DLL or a test fake)."""
    for name, (argtypes, restype) in SIGNATURES.items():
        fn = getattr(lib, name)
        fn.argtypes, fn.restype = argtypes, restype
    return lib


def q_from_bsepr_mdeg(bsepr: list[float]) -> F64:
    b, s, e, p, r = (v / _MDEG for v in bsepr)
    return np.radians(np.array([b, s, -e, -p - 90.0, r], dtype=np.float64))


def usna_pitch_deg(q_rad: F64) -> float:
    """The toolbox's XYZPR pitch (relative to the base): -(q2 + q3 + q4) - 90° here."""
    return -math.degrees(float(q_rad[1] + q_rad[2] + q_rad[3])) - 90.0


class UsbcDllArm:
    """Satisfies :class:`rigconsole.hardware.protocols.ArmDevice` over RobotDll.dll."""

    def __init__(self, arm: ArmConfig, lib: Any, clock: Clock, *, timeout_s: float = 60.0):
        self.lib = lib
        self.kin = ArmKinematics(arm)
        self._clock = clock
        self._timeout_s = timeout_s
        self._q_min = np.array([j.min_rad for j in arm.joints])
        self._q_max = np.array([j.max_rad for j in arm.joints])
        self._max_opening_m = arm.gripper.max_opening_m
        self._lock = threading.RLock()
        self._initialized = self._homed = False
        self._busy: str | None = None
        self._fault: ArmFault | None = None
        self._target: F64 | None = None

    @property
    def initialized(self) -> bool:
        return self._initialized and self._fault is None

    @property
    def homed(self) -> bool:
        return self._homed and self._fault is None

    @property
    def busy(self) -> str | None:
        return self._busy

    @property
    def fault(self) -> ArmFault | None:
        return self._fault

    def connect(self) -> None:
        """Nothing to open: the DLL's initialize does both (RInitialize's mode 1: motors off)."""

    def initialize(self) -> None:
        self._busy = "initializing"
        try:
            with self._lock:
                self._fault = None
                self._call("RInitialize")
                self._wait("RIsInitDone", "initialize")
                if not self._call("RControl", ctypes.c_char(b"A"), 1):
                    raise self._latch(ArmFault("controller_error", "RControl('A', on) refused"))
                self._call("RDefineVector", _VECTOR, 1)
                self._initialized = True
        finally:
            self._busy = None

    def home(self) -> None:
        if not self.initialized:
            raise NotReady("arm", "initialize the arm before homing")
        self._busy, self._homed = "homing", False
        try:
            with self._lock:
                self._call("RHome", ctypes.c_char(b"A"))
                self._wait("RIsHomeDone", "homing")
                self._homed = True
        finally:
            self._busy = None

    def send_setpoint(self, q_rad: F64) -> F64:
        q = np.clip(np.asarray(q_rad, dtype=np.float64), self._q_min, self._q_max)
        with self._lock:
            self._check_error()
            if self._call("RIsMotionDone") != 1:
                return q  # a move runs: the newest setpoint waits for it
            if self._target is not None and np.max(np.abs(q - self._target)) < 1e-4:
                return q
            tcp_m = self.kin.tcp_m(q)
            xyz_um = [round(v * 1e6) for v in tcp_m]
            pitch = round(usna_pitch_deg(q) * _MDEG)
            roll = round(math.degrees(float(q[4])) * _MDEG)
            self._call("RAddToVecXYZPR", _VECTOR, 1, *xyz_um, pitch, roll, 1)
            if not self._call("RMoveJoint", _VECTOR, 1):
                raise self._latch(ArmFault("controller_error", "RMoveJoint refused"))
            self._target = q
        return q

    def read_joints(self) -> F64:
        with self._lock:
            cells = [ctypes.c_double(0.0) for _ in range(5)]
            if not self._call("RGetBSEPR", *(ctypes.pointer(c) for c in cells)):
                raise DeviceError("arm", "RGetBSEPR failed")
            return q_from_bsepr_mdeg([c.value for c in cells])

    def set_gripper(self, opening_m: float) -> float:
        sent = float(np.clip(opening_m, 0.0, self._max_opening_m))
        with self._lock:
            self._check_error()
            self._call("RGripMetric", round(sent * 1000.0))
        return round(sent * 1000.0) / 1000.0

    def read_gripper(self) -> float:
        try:
            with self._lock:
                return float(self._call("RGetJaw")) / 1000.0
        except Exception:  # a state read never raises
            return 0.0

    def stop(self) -> None:
        """Drop the pending setpoint. The DLL cannot abort a move in progress without turning
        control off, which this does only on a fault."""
        self._target = None

    def close(self) -> None:
        with contextlib.suppress(Exception), self._lock:  # closing never raises
            self._call("RControl", ctypes.c_char(b"A"), 0)

    # ---- helpers -------------------------------------------------------------------------
    def _call(self, name: str, *args: Any) -> int:
        return int(getattr(self.lib, name)(*args))

    def _wait(self, done_fn: str, what: str) -> None:
        deadline = self._clock.now() + self._timeout_s
        while self._call(done_fn) != 1:
            self._check_error()
            if self._clock.now() > deadline:
                raise self._latch(ArmFault(f"{what}_timeout", f"{what} did not finish"))
            self._clock.sleep(0.05)

    def _check_error(self) -> None:
        if self._fault is not None:
            raise self._fault
        code = self._call("RIsError")
        if code:
            kind = "emergency" if code == ERROR_EMERGENCY else "controller_error"
            raise self._latch(ArmFault(kind, f"RIsError() = {code}"))

    def _latch(self, fault: ArmFault) -> ArmFault:
        if self._fault is None:
            self._fault = fault
        self._initialized = False
        with contextlib.suppress(Exception):  # best effort: the fault stands
            self._call("RControl", ctypes.c_char(b"A"), 0)
        return self._fault
