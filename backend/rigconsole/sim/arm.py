"""The simulated arm: tracks joint setpoints under its speed and acceleration limits, needs
initializing and homing (each takes time, like the real controller), and has a gripper.

Motion is integrated lazily from the injected clock, so a faster-than-real-time clock makes
homing and long moves finish quickly in tests.
"""

from __future__ import annotations

import threading

import numpy as np

from rigconsole.clock import Clock
from rigconsole.config import ArmConfig
from rigconsole.hardware.errors import DeviceError, NotReady
from rigconsole.hardware.protocols import F64

_MAX_SUBSTEP_S = 0.002
_MAX_SUBSTEPS = 25


class SimArm:
    """Satisfies :class:`rigconsole.hardware.protocols.ArmDevice`."""

    def __init__(self, arm: ArmConfig, clock: Clock, *, start_q_rad: F64 | None = None) -> None:
        self._cfg = arm
        self._clock = clock
        self._q_min = np.array([j.min_rad for j in arm.joints])
        self._q_max = np.array([j.max_rad for j in arm.joints])
        self._v_max = np.array([j.max_speed_rad_s for j in arm.joints])
        self._a_max = np.array([j.max_accel_rad_s2 for j in arm.joints])
        home = np.array(arm.named_poses["home"], dtype=np.float64)
        self._q = home.copy() if start_q_rad is None else np.asarray(start_q_rad, dtype=float)
        self._qd = np.zeros(5)
        self._target = self._q.copy()
        self._moving = False  # False: at rest at the target (nothing to integrate)
        self._gripper_m = 0.0
        self._gripper_target_m = 0.0
        self._t = clock.now()
        self._initialized = False
        self._homed = False
        self._busy: str | None = None
        self._fault: str | None = None
        self._lock = threading.Lock()

    # ---- status --------------------------------------------------------------------------
    @property
    def initialized(self) -> bool:
        return self._initialized

    @property
    def homed(self) -> bool:
        return self._homed

    @property
    def busy(self) -> str | None:
        return self._busy

    @property
    def fault(self) -> str | None:
        """Simulation: the injected controller fault, if any (:meth:`inject_fault`)."""
        return self._fault

    def inject_fault(self, reason: str | None) -> None:
        """Simulation: a controller fault (the arm brakes to rest; setpoints, initializing and
        homing fail with a DeviceError until it is cleared with None; the encoders still
        read)."""
        if reason is not None:
            self.stop()
        self._fault = reason

    def power_on(self) -> None:
        """Simulation: the controller as at power-on: at the start pose, at rest, not
        initialized, not homed, no fault."""
        home = np.array(self._cfg.named_poses["home"], dtype=np.float64)
        with self._lock:
            self._t = self._clock.now()
            self._q, self._target, self._qd = home.copy(), home.copy(), np.zeros(5)
            self._moving = False
            self._gripper_m = self._gripper_target_m = 0.0
            self._initialized = self._homed = False
            self._fault = None

    def _check_fault(self) -> None:
        if self._fault is not None:
            raise DeviceError("arm", f"controller fault: {self._fault}")

    # ---- sequences -----------------------------------------------------------------------
    def initialize(self) -> None:
        self._check_fault()
        self._busy = "initializing"
        try:
            self._clock.sleep(self._cfg.initialize_time_s)
            self._initialized = True
        finally:
            self._busy = None

    def home(self) -> None:
        self._check_fault()
        if not self._initialized:
            raise NotReady("arm", "initialize the arm before homing")
        self._busy = "homing"
        self._homed = False
        try:
            self._clock.sleep(self._cfg.homing_time_s)
            with self._lock:
                self._advance()
                self._q = np.array(self._cfg.named_poses["home"], dtype=np.float64)
                self._qd[:] = 0.0
                self._target = self._q.copy()
                self._moving = False
            self._homed = True
        finally:
            self._busy = None

    # ---- motion --------------------------------------------------------------------------
    def send_setpoint(self, q_rad: F64) -> F64:
        self._check_fault()
        sent = np.clip(np.asarray(q_rad, dtype=np.float64), self._q_min, self._q_max)
        with self._lock:
            self._advance()
            if self._initialized and self._busy is None:
                if self._moving or sent.tobytes() != self._target.tobytes():
                    self._moving = True
                self._target = sent
        return sent

    def read_joints(self) -> F64:
        with self._lock:
            self._advance()
            return self._q.copy()

    def read_velocity(self) -> F64:
        with self._lock:
            self._advance()
            return self._qd.copy()

    def set_gripper(self, opening_m: float) -> float:
        sent = float(np.clip(opening_m, 0.0, self._cfg.gripper.max_opening_m))
        with self._lock:
            self._advance()
            self._gripper_target_m = sent
        return sent

    def read_gripper(self) -> float:
        with self._lock:
            self._advance()
            return self._gripper_m

    def stop(self) -> None:
        with self._lock:
            self._advance()
            # brake at full deceleration: aim at the stopping point
            stop_dist = self._qd * np.abs(self._qd) / (2 * self._a_max)
            self._target = np.clip(self._q + stop_dist, self._q_min, self._q_max)
            self._moving = True

    def close(self) -> None:
        self.stop()

    def place(self, q_rad: F64) -> None:
        """Simulation only: put the arm at rest at ``q_rad`` (test and benchmark set-up)."""
        q = np.clip(np.asarray(q_rad, dtype=np.float64), self._q_min, self._q_max)
        with self._lock:
            self._advance()
            self._q, self._target, self._qd = q.copy(), q.copy(), np.zeros(5)
            self._moving = False

    # ---- integration ---------------------------------------------------------------------
    def _advance(self) -> None:
        now = self._clock.now()
        remaining = now - self._t
        self._t = now
        if not self._moving and self._gripper_m == self._gripper_target_m:
            return  # at rest at the target: the integration below would change nothing
        # at most _MAX_SUBSTEPS per call: a fast simulated clock must not starve the caller
        step_s = max(_MAX_SUBSTEP_S, remaining / _MAX_SUBSTEPS)
        while remaining > 1e-12:
            dt = min(step_s, remaining)
            remaining -= dt
            self._substep(dt)
        self._moving = bool(np.any(self._qd)) or not np.array_equal(self._q, self._target)

    def _substep(self, dt: float) -> None:
        err = self._target - self._q
        # fastest approach that can still brake to zero at the target
        v_des = np.sign(err) * np.minimum(self._v_max, np.sqrt(2 * self._a_max * np.abs(err)))
        dv = np.clip(v_des - self._qd, -self._a_max * dt, self._a_max * dt)
        self._qd = self._qd + dv
        self._q = np.clip(self._q + self._qd * dt, self._q_min, self._q_max)
        # settle: a joint that can brake to zero within one step and is within one step of
        # its target stops there (the discrete approach above otherwise chatters around it
        # for ever, a limit cycle of +-0.01 rad/s that no servo drive shows)
        a_dt = self._a_max * dt
        settled = (np.abs(self._target - self._q) <= a_dt * dt) & (np.abs(self._qd) <= a_dt)
        if settled.any():
            self._q = np.where(settled, self._target, self._q)
            self._qd = np.where(settled, 0.0, self._qd)
        # the gripper's lead screw runs at constant speed
        g_err = self._gripper_target_m - self._gripper_m
        g_step = self._cfg.gripper.speed_m_s * dt
        self._gripper_m += float(np.clip(g_err, -g_step, g_step))
