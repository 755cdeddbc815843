"""The fixed-rate servo loop: owns time (an injected Clock), the newest command, and the arm's
setpoint stream. Runs in its own thread so asyncio never delays a tick; ``tick()`` can be
called directly by tests with a ManualClock.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from rigconsole.clock import Clock
from rigconsole.config import ArmConfig, ServoConfig
from rigconsole.control.commands import (
    Command,
    GotoCommand,
    JogFrame,
    Mode,
    ServoStatus,
    StopCommand,
    TrajectoryCommand,
    VelocityCommand,
)
from rigconsole.control.servo import Guard, ServoParams, ServoState, servo_step
from rigconsole.hardware.errors import DeviceError
from rigconsole.hardware.protocols import F64, ArmDevice
from rigconsole.kinematics.arm import ArmKinematics

log = logging.getLogger(__name__)

TickHook = Callable[["LoopSnapshot"], None]


@dataclass(frozen=True)
class LoopSnapshot:
    """What one tick produced; read by the API and the state streams."""

    t_s: float
    tick: int
    setpoint_q_rad: F64
    setpoint_qd_rad_s: F64
    measured_q_rad: F64
    status: ServoStatus
    mode: Mode
    speed_level: int
    speed_fraction: float
    command_source: str | None
    command_seq: int | None


@dataclass
class TickStats:
    """Real-time tick timing (compute time and period), a bounded window."""

    periods_s: deque[float] = field(default_factory=lambda: deque(maxlen=2000))
    compute_s: deque[float] = field(default_factory=lambda: deque(maxlen=2000))
    overruns: int = 0

    def summary(self) -> dict[str, float]:
        def pct(values: deque[float]) -> tuple[float, float]:
            """(p50, p99) in ms, in one pass."""
            if not values:
                return 0.0, 0.0
            p50, p99 = np.percentile(np.fromiter(values, float), (50, 99)) * 1000
            return float(p50), float(p99)

        period, compute = pct(self.periods_s), pct(self.compute_s)
        return {
            "period_ms_p50": period[0],
            "period_ms_p99": period[1],
            "compute_ms_p50": compute[0],
            "compute_ms_p99": compute[1],
            "period_ms_max": max(self.periods_s, default=0.0) * 1000,
            "compute_ms_max": max(self.compute_s, default=0.0) * 1000,
            "overruns": float(self.overruns),
        }


class ServoLoop:
    def __init__(
        self,
        arm_cfg: ArmConfig,
        servo_cfg: ServoConfig,
        arm: ArmDevice,
        kin: ArmKinematics,
        clock: Clock,
        *,
        guard: Guard | None = None,
    ) -> None:
        self.params = ServoParams.from_config(arm_cfg, servo_cfg)
        self.cfg = servo_cfg
        self.arm = arm
        self.kin = kin
        self.clock = clock
        self.guard = guard
        self.mode = Mode.JOINT
        self.speed_level = servo_cfg.default_speed_level
        self.stats = TickStats()
        self.hooks: list[TickHook] = []
        self.status_listeners: list[Callable[[ServoStatus, ServoStatus, str | None], None]] = []
        self._lock = threading.Lock()
        self._command: Command | None = None
        q0 = arm.read_joints()
        self._state = ServoState(q0, np.zeros(5))
        self._tick = 0
        self._snapshot = self._make_snapshot(q0)
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._last_real: float | None = None
        self._resync = threading.Event()
        # run first in the servo thread (the core raises its scheduling priority there)
        self.thread_setup: Callable[[], None] | None = None

    # ---- commands (thread-safe) ----------------------------------------------------------
    @property
    def speed_fraction(self) -> float:
        return self.cfg.speed_levels[self.speed_level]

    def set_speed_level(self, level: int) -> int:
        self.speed_level = max(0, min(len(self.cfg.speed_levels) - 1, level))
        return self.speed_level

    def set_mode(self, mode: Mode) -> None:
        self.mode = mode

    def command_velocity(
        self,
        mode: Mode,
        velocity: tuple[float, float, float, float, float],
        *,
        hold_s: float | None = None,
        source: str = "api",
        seq: int = 0,
        frame: JogFrame = JogFrame.BASE,
        R_link3_camera: F64 | None = None,
    ) -> VelocityCommand:
        """Hold a velocity for ``hold_s`` (a REST jog) or for the watchdog timeout (teleop);
        xyz jogs in ``frame`` (control/commands.py)."""
        now = self.clock.now()
        hold = self.cfg.command_timeout_s if hold_s is None else hold_s
        cmd = VelocityCommand(mode, velocity, now, now + hold, source, seq, frame, R_link3_camera)
        with self._lock:
            self._command = cmd
        self.mode = mode
        return cmd

    def command_goto(self, q_goal_rad: F64, *, source: str = "api", label: str = "") -> None:
        q = np.asarray(q_goal_rad, dtype=np.float64)
        with self._lock:
            self._command = GotoCommand(q, self.clock.now(), source, label)

    def command_trajectory(
        self, q_rad: F64, *, plan_id: int = 0, source: str = "plan"
    ) -> TrajectoryCommand:
        """Follow a planned trajectory (K, 5) sampled every servo period."""
        cmd = TrajectoryCommand(np.asarray(q_rad, dtype=np.float64), self.clock.now(), source,
                                plan_id)  # fmt: skip
        with self._lock:
            self._command = cmd
        return cmd

    def command_stop(self, source: str = "api") -> None:
        with self._lock:
            self._command = StopCommand(self.clock.now(), source)

    def current_command(self) -> Command | None:
        with self._lock:
            return self._command

    def request_resync(self) -> None:
        """At the next tick, take the measured joints as the setpoint, at rest (simulation and
        tests place the arm elsewhere). The servo thread does it: it alone writes the state.
        The current command is dropped now; commands given after this call stand."""
        with self._lock:
            self._command = None
        self._resync.set()

    def snapshot(self) -> LoopSnapshot:
        return self._snapshot

    # ---- the tick ------------------------------------------------------------------------
    def tick(self) -> LoopSnapshot:
        t_real = time.perf_counter()
        now = self.clock.now()
        with self._lock:
            command = self._command
            state = self._state
        prev_status = state.status
        if not (self.arm.homed and self.arm.busy is None):
            # not ready (initializing, homing, faulted controller): the setpoint follows the
            # measured pose and no command survives, so nothing stale is sent afterwards
            measured = self._safe_read(state.q_rad)
            nxt = ServoState(measured, np.zeros(5), ServoStatus.NOT_READY)
            with self._lock:
                if self._command is command:
                    self._command = None
        else:
            if prev_status is ServoStatus.NOT_READY or self._resync.is_set():
                # ready again (after homing), or the arm was placed elsewhere: start from where
                # the arm is, at rest. Only this thread writes the servo state, so no tick can
                # send a pre-homing setpoint.
                self._resync.clear()
                q = self._safe_read(state.q_rad)
                state = ServoState(q, np.zeros(5))
                if self.guard is not None:
                    self.guard.reset()
            result = servo_step(
                state, command, now, self.speed_fraction, self.params, self.kin, self.guard
            )
            nxt = result.state
            try:
                self.arm.send_setpoint(nxt.q_rad)
                measured = self.arm.read_joints()
            except DeviceError as exc:
                if prev_status is not ServoStatus.FAULT:  # once, not at 100 Hz
                    log.error("arm fault: %s", exc)
                self.arm.stop()
                nxt = ServoState(state.q_rad, np.zeros(5), ServoStatus.FAULT)
                # the controller's last reading, not the setpoint: a fault must not make the
                # reported pose jump (the next, not-ready tick reads the same counts)
                measured = self._safe_read(state.q_rad)
            with self._lock:
                if result.command_done and self._command is command:
                    self._command = None
        with self._lock:
            self._state = nxt
            self._tick += 1
            self._snapshot = self._make_snapshot(measured)
        snap = self._snapshot
        if nxt.status != prev_status:
            source = command.source if command is not None else None
            for listener in self.status_listeners:
                listener(prev_status, nxt.status, source)
        for hook in self.hooks:
            hook(snap)
        self._record_timing(t_real)
        return snap

    def _safe_read(self, fallback: F64) -> F64:
        try:
            return self.arm.read_joints()
        except DeviceError:
            return fallback

    def _make_snapshot(self, measured: F64) -> LoopSnapshot:
        cmd = self._command
        seq = cmd.seq if isinstance(cmd, VelocityCommand) else None
        return LoopSnapshot(
            t_s=self.clock.now(),
            tick=self._tick,
            setpoint_q_rad=self._state.q_rad,
            setpoint_qd_rad_s=self._state.qd_rad_s,
            measured_q_rad=measured,
            status=self._state.status,
            mode=self.mode,
            speed_level=self.speed_level,
            speed_fraction=self.speed_fraction,
            command_source=cmd.source if cmd is not None else None,
            command_seq=seq,
        )

    def _record_timing(self, t_start: float) -> None:
        t_end = time.perf_counter()
        self.stats.compute_s.append(t_end - t_start)
        if self._last_real is not None:
            self.stats.periods_s.append(t_start - self._last_real)
        self._last_real = t_start

    # ---- the thread ----------------------------------------------------------------------
    def start(self) -> None:
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="servo-loop", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self.arm.stop()

    def _run(self) -> None:
        if self.thread_setup is not None:
            self.thread_setup()
        dt = self.params.dt_s
        next_t = self.clock.now()
        while not self._stop.is_set():
            try:
                self.tick()
            except Exception:  # the loop must survive anything; the arm is stopped
                log.exception("servo tick failed; stopping the arm")
                self.arm.stop()
            next_t += dt
            lag = next_t - self.clock.now()
            if lag > 0:
                self.clock.sleep(lag)
            else:
                self.stats.overruns += 1
                if lag < -5 * dt:  # far behind: resynchronise rather than burst
                    next_t = self.clock.now()
