"""The rig as a service: devices, the servo loop, cached device readings, long operations
(initialize, home) in worker threads, and the event log. The API talks only to this.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from rigconsole.clock import Clock
from rigconsole.collision import CapsuleModel, WorldHolder, WorldSettings
from rigconsole.collision.scene import StaticScene
from rigconsole.config import ConsoleConfig
from rigconsole.control.commands import Mode, ServoStatus
from rigconsole.control.guard import CollisionGuard
from rigconsole.control.lease import ControlLease
from rigconsole.control.loop import LoopSnapshot, ServoLoop
from rigconsole.errors import BadRequest, Conflict
from rigconsole.hardware.errors import DeviceError
from rigconsole.hardware.registry import Devices
from rigconsole.kinematics.arm import ArmKinematics
from rigconsole.mapping.scanner import ScanService
from rigconsole.mapping.sensors import Calibration
from rigconsole.planning.goals import Goal
from rigconsole.planning.service import PlanService
from rigconsole.storage.db import EventLog
from rigconsole.storage.scans import ScanStore
from rigconsole.video.figures import VideoFigures
from rigconsole.viz.null import NullViz, PlanView

log = logging.getLogger(__name__)

POLL_PERIOD_S = 0.1
RECONNECT_PERIOD_S = 2.0


@dataclass
class DeviceReading:
    value: Any = None
    t_s: float = 0.0  # real (monotonic) time of the reading
    fault: str | None = None


class RigService:
    def __init__(
        self, cfg: ConsoleConfig, devices: Devices, clock: Clock, events: EventLog
    ) -> None:
        self.cfg = cfg
        self.devices = devices
        self.clock = clock
        self.events = events
        self.kin = ArmKinematics(cfg.arm)
        self.capsules = CapsuleModel(cfg.arm, self.kin)
        g = cfg.guard
        scene = StaticScene.from_primitives(g.scene)  # known geometry, guarded from start-up
        self.world = WorldHolder(
            WorldSettings(floor_z_m=g.floor_z_m, horizon_m=g.horizon_m, scene=scene)
        )
        self.guard = CollisionGuard(g, self.capsules, self.world, clock)
        self.guard.add_listener(lambda kind, msg, data: events.post(kind, msg, data=data))
        # one operator connection commands at a time (control/lease.py; /ws/teleop)
        self.lease = ControlLease(
            cfg.teleop, clock, lambda kind, msg, data: events.post(kind, msg, data=data)
        )
        self.loop = ServoLoop(cfg.arm, cfg.servo, devices.arm, self.kin, clock, guard=self.guard)
        self.loop.status_listeners.append(self._on_status)
        if devices.sim is not None:
            sim = devices.sim
            self.loop.hooks.append(lambda snap: sim.observe(snap.measured_q_rad))
        self.calibrations = [Calibration(s.table_v, s.table_m) for s in cfg.rig.range.sensors]
        self.ptu_reading = DeviceReading(value=(0.0, 0.0))
        self.range_reading = DeviceReading(value=(0.0, 0.0))
        self.ptu_limits_rad = (-2.77, 2.77, -0.81, 0.52)
        self._ptu_lock = threading.Lock()
        self._op_lock = threading.Lock()
        self._operation: str | None = None
        self._operation_error: str | None = None
        self._stop = threading.Event()
        self._poller = threading.Thread(target=self._poll, name="device-poller", daemon=True)
        # scans (mapping/scanner.py) pace on the devices' clock: simulated time in simulation
        scan_clock = devices.sim.clock if devices.sim is not None else clock
        self.scanner = ScanService(self, ScanStore(events.db), scan_clock)
        # the 3D view (viz/service.py) once the app starts it; a no-op while it is off
        self.viz: PlanView = NullViz()
        # autonomous motion (planning/service.py): plans on its own worker thread
        self.plans = PlanService(self)
        # stereo video (video/service.py) once the app starts it; None while it is off
        self.video: VideoFigures | None = None

    # ---- lifecycle -----------------------------------------------------------------------
    def start(self) -> None:
        compile_s = self.world.warmup()  # numba kernels compiled before the first tick
        log.info("collision kernels ready in %.2f s", compile_s)
        self.plans.start()  # the planner's kernels compile on its worker thread
        self._connect_ptu()
        self._connect_ranges()
        self.loop.start()
        self._poller.start()
        self.scanner.load_map()  # the stored active map feeds the guard after a restart
        self.events.record("startup", "rigconsole started", data={"simulated": self.simulated})

    def close(self) -> None:
        self._stop.set()
        self.scanner.close()
        self.plans.close()
        self.loop.stop()
        if self._poller.is_alive():
            self._poller.join(timeout=2.0)
        self.devices.ptu.stop()
        self.devices.close()

    @property
    def simulated(self) -> bool:
        return self.devices.sim is not None

    def _connect_ptu(self) -> bool:
        try:
            self.devices.ptu.connect()
            self.ptu_limits_rad = self.devices.ptu.limits_rad()
            if self.ptu_reading.fault:
                self.events.record("device_recovered", "PTU reconnected", data={"device": "ptu"})
            self.ptu_reading.fault = None
            return True
        except DeviceError as exc:
            self._device_fault(self.ptu_reading, "ptu", str(exc))
            return False

    def _connect_ranges(self) -> bool:
        try:
            self.devices.ranges.connect()
            if self.range_reading.fault:
                self.events.record(
                    "device_recovered", "range sensors reconnected", data={"device": "range"}
                )
            self.range_reading.fault = None
            return True
        except DeviceError as exc:
            self._device_fault(self.range_reading, "range", str(exc))
            return False

    def _device_fault(self, reading: DeviceReading, device: str, message: str) -> None:
        if reading.fault is None:
            log.error("%s fault: %s", device, message)
            self.events.record("device_fault", message, data={"device": device})
        reading.fault = message

    def _poll(self) -> None:
        last_retry = 0.0
        while not self._stop.wait(POLL_PERIOD_S):
            now = time.monotonic()
            retry = now - last_retry > RECONNECT_PERIOD_S
            self._poll_ptu(retry)
            self._poll_ranges(retry)
            if retry:
                last_retry = now

    def _poll_ptu(self, retry: bool) -> None:
        if self.ptu_reading.fault and not (retry and self._connect_ptu()):
            return
        try:
            with self._ptu_lock:
                pos = self.devices.ptu.read_position()
            self.ptu_reading.value, self.ptu_reading.t_s = pos, time.monotonic()
        except DeviceError as exc:
            self._device_fault(self.ptu_reading, "ptu", str(exc))

    def _poll_ranges(self, retry: bool) -> None:
        if self.range_reading.fault and not (retry and self._connect_ranges()):
            return
        try:
            volts = self.devices.ranges.read_voltages()
            self.range_reading.value, self.range_reading.t_s = volts, time.monotonic()
        except DeviceError as exc:
            self._device_fault(self.range_reading, "range", str(exc))

    def _on_status(self, old: ServoStatus, new: ServoStatus, source: str | None) -> None:
        # runs on the control thread: queue the events, never wait for the disk
        if new is ServoStatus.STALE:
            self.events.post(
                "watchdog_stop", "command timed out; decelerating", data={"source": source}
            )
        elif new is ServoStatus.FAULT:
            self.events.post("device_fault", "arm fault; stopped", data={"device": "arm"})

    # ---- long operations -----------------------------------------------------------------
    @property
    def operation(self) -> str | None:
        return self._operation

    def _run_operation(self, name: str, role: str, fn: Callable[[], None]) -> None:
        with self._op_lock:
            if self._operation is not None:
                raise Conflict(f"{self._operation} is running")
            self._operation = name
            self._operation_error = None

        def run() -> None:
            try:
                fn()
                self.events.record(name, f"{name} complete", role=role)
            except DeviceError as exc:
                self._operation_error = str(exc)
                self.events.record("device_fault", f"{name} failed: {exc}", role=role)
            finally:
                self._operation = None

        threading.Thread(target=run, name=f"op-{name}", daemon=True).start()

    def initialize(self, role: str) -> None:
        self.events.record("initialize", "initialize requested", role=role)
        self._run_operation("initialize", role, self.devices.arm.initialize)

    def home(self, role: str) -> None:
        if not self.devices.arm.initialized:
            raise Conflict("the arm is not initialized: POST /api/robot/initialize first")

        def do_home() -> None:
            self.loop.command_stop("home")
            self.devices.arm.home()
            self.loop.resync()

        self.events.record("home", "homing requested", role=role)
        self._run_operation("home", role, do_home)

    # ---- motion --------------------------------------------------------------------------
    def _require_ready(self) -> None:
        arm = self.devices.arm
        if arm.busy is not None:
            raise Conflict(f"the arm is {arm.busy}")
        if not arm.homed:
            raise Conflict("the arm is not homed: POST /api/robot/home first")

    def _require_no_scan(self) -> None:
        if self.scanner.active is not None:
            raise Conflict(f"scan {self.scanner.active} is running: the arm is held still")

    def jog(
        self, mode: Mode, velocity: tuple[float, float, float, float, float], duration_s: float
    ) -> float:
        self._require_ready()
        self._require_no_scan()
        if duration_s > self.cfg.servo.max_jog_duration_s:
            raise BadRequest(
                f"duration_s is at most {self.cfg.servo.max_jog_duration_s}", field="duration_s"
            )
        cmd = self.loop.command_velocity(mode, velocity, hold_s=duration_s, source="api")
        return cmd.expires_at_s

    def goto(self, q_goal_rad: np.ndarray[Any, Any], label: str, role: str) -> dict[str, Any]:
        """Plan, then execute (planning/service.py): a collision-free path, under the guard.
        ``label`` names a pose when the goal is one. Returns the plan's summary."""
        self._require_ready()
        self._require_no_scan()
        try:
            self.kin.check_limits(q_goal_rad)
        except ValueError as exc:
            raise BadRequest(str(exc), field="q_rad") from exc
        goal = Goal(pose=label) if label else Goal(q_rad=tuple(float(v) for v in q_goal_rad))
        plan = self.plans.goto(goal, role)
        self.events.record(
            "goto",
            f"goto {label or 'joint goal'} (plan {plan['id']})",
            role=role,
            data={"q_goal_rad": [float(v) for v in q_goal_rad], "plan_id": plan["id"]},
        )
        return plan

    def set_override(self, active: bool, role: str) -> None:
        if active:
            self._require_ready()
        self.guard.set_override(active, by=role)

    def set_unmapped(self, active: bool, role: str) -> None:
        """The held acknowledgement of motion without a scanned map (control/guard.py)."""
        if active:
            self._require_ready()
        self.guard.set_unmapped(active, by=role)

    def stop(self, role: str) -> None:
        self.loop.command_stop(source="api")
        self.events.record("stop", "stop requested", role=role)

    def gripper(self, opening_m: float) -> float:
        self._require_ready()
        return self.devices.arm.set_gripper(opening_m)

    # ---- PTU -----------------------------------------------------------------------------
    def ptu_move(self, pan_rad: float, tilt_rad: float) -> tuple[float, float]:
        pmin, pmax, tmin, tmax = self.ptu_limits_rad
        if not pmin <= pan_rad <= pmax:
            raise BadRequest(f"pan_rad must be within [{pmin:.3f}, {pmax:.3f}]", field="pan_rad")
        if not tmin <= tilt_rad <= tmax:
            raise BadRequest(f"tilt_rad must be within [{tmin:.3f}, {tmax:.3f}]", field="tilt_rad")
        if self.ptu_reading.fault:
            raise DeviceError("ptu", self.ptu_reading.fault)
        with self._ptu_lock:
            try:
                return self.devices.ptu.move_to(pan_rad, tilt_rad)
            except DeviceError as exc:
                self._device_fault(self.ptu_reading, "ptu", str(exc))
                raise

    # ---- state ---------------------------------------------------------------------------
    def distances_m(self, voltages_v: tuple[float, ...]) -> list[float]:
        """Calibrated distances; NaN where the reading is outside the sensor's range."""
        out = []
        for cal, v in zip(self.calibrations, voltages_v, strict=False):
            d = cal.distance_m(v)
            out.append(float("nan") if d is None else d)
        return out

    def snapshot(self) -> LoopSnapshot:
        return self.loop.snapshot()
