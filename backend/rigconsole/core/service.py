"""The control core: the devices, the servo loop (sole writer of the servo state), the guard,
the guard's collision world, the motion arbiter and the device poller — everything that moves
the rig. It runs in its own process (core/process.py); tests may build it in-process with a
manual clock and call :meth:`CoreService.tick` themselves.

Requests arrive as ``handle(method, kwargs)`` (core/process.py dispatches them from the web
process); each is checked by the arbiter first. The newest state goes out through ``publish``
(a seqlock in shared memory) after every tick; events go out through ``post_event``. Neither
ever waits for the web process.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from rigconsole.clock import Clock
from rigconsole.collision import CapsuleModel, UnknownSpace, WorldHolder, WorldSettings
from rigconsole.collision import world as collision_world
from rigconsole.collision.scene import StaticScene
from rigconsole.config import ConsoleConfig
from rigconsole.control.commands import (
    JogFrame,
    Mode,
    ServoStatus,
    StopCommand,
    TrajectoryCommand,
    VelocityCommand,
)
from rigconsole.control.guard import CollisionGuard, GuardStatus
from rigconsole.control.loop import LoopSnapshot, ServoLoop
from rigconsole.control.servo import ServoState, trajectory_index
from rigconsole.core.arbiter import Action, ArmFlags, MotionArbiter, Phase
from rigconsole.core.devices import PolledDevices
from rigconsole.core.publish_gate import PublishGate
from rigconsole.core.registry import Devices
from rigconsole.core.sim_requests import handle_sim
from rigconsole.core.state import CoreState, PlanRun, SimTruth
from rigconsole.errors import BadRequest, Refused
from rigconsole.hardware.errors import DeviceError
from rigconsole.kinematics.arm import ArmKinematics
from rigconsole.kinematics.head import pose_link3_head

log = logging.getLogger(__name__)

EventSink = Callable[[str, str, dict[str, Any], str], None]  # kind, message, data, role
_AT_REST_RAD_S = 1e-3
_TIMING_EVERY = 100  # ticks: the timing figures refresh once a second at 100 Hz
_REST_PUBLISH_PERIOD_S = 0.1  # at rest the published state only refreshes its tick and time
# nothing moves in these (the device poller reads the PTU and the sensors slower then)
_RESTING_PHASES = (Phase.WARMING_UP, Phase.NOT_INITIALIZED, Phase.NOT_HOMED, Phase.IDLE)


class CoreService:
    def __init__(
        self,
        cfg: ConsoleConfig,
        devices: Devices,
        clock: Clock,
        *,
        post_event: EventSink,
        publish: Callable[[CoreState], None] | None = None,
        scheduling: str = "default",
    ) -> None:
        self.cfg = cfg
        self.devices = devices
        self.clock = clock
        self._changes = 0  # requests handled and events posted: each publishes a fresh state
        self.post_event = self._counted(post_event)
        self.scheduling = scheduling
        self.started_s = time.monotonic()
        self.kin = ArmKinematics(cfg.arm)
        self.capsules = CapsuleModel(cfg.arm, self.kin)
        g = cfg.guard
        scene = StaticScene.from_primitives(g.scene)  # known geometry, guarded from start-up
        self.world = WorldHolder(
            WorldSettings(floor_z_m=g.floor_z_m, horizon_m=g.horizon_m, scene=scene)
        )
        self.guard = CollisionGuard(g, self.capsules, self.world, clock)
        self.guard.add_listener(lambda kind, msg, data: self.post_event(kind, msg, data, ""))
        self.arbiter = MotionArbiter()
        self.loop = ServoLoop(cfg.arm, cfg.servo, devices.arm, self.kin, clock, guard=self.guard)
        self.loop.status_listeners.append(self._on_status)
        self.polled = PolledDevices(cfg, devices, self._device_event, busy=self._busy)
        self._publish = publish
        self._gate = PublishGate(_REST_PUBLISH_PERIOD_S)
        self._plan: PlanRun | None = None
        self._plan_cmd: TrajectoryCommand | None = None
        self._plan_tick = 0
        self._operation_error: str | None = None
        self._last_heartbeat_s: float | None = None
        self._web_link_ok = True
        self._timing_cache: dict[str, float] | None = None
        self._timing_tick = 0
        sim = devices.sim
        if sim is not None:
            self.loop.hooks.append(lambda snap: sim.observe(snap.measured_q_rad))
        self.loop.hooks.append(self._after_tick)

    # ---- lifecycle -----------------------------------------------------------------------
    def warm_up(self) -> float:
        """Compile (or load from numba's cache) every kernel the guard calls, then accept
        motion. Until then the arbiter answers ``warming_up``."""
        t0 = time.perf_counter()
        collision_world.warmup()
        # one guarded step at rest: the guard's own path (self-clearance batch included)
        q = self.devices.arm.read_joints()
        rest = ServoState(q, np.zeros(5))
        self.guard(rest, rest, np.zeros(5), self.loop.params)
        self.guard.reset()
        self.arbiter.set_warm()
        return time.perf_counter() - t0

    def start(self) -> None:
        """Connect the serial devices, start the poller and the servo thread (the loop runs
        from the first moment, refusing motion until warm), then warm up."""
        self.polled.start()
        self.loop.start()
        compile_s = self.warm_up()
        self.post_event("core_ready", f"control core ready ({compile_s:.2f} s warm-up)",
                        {"warmup_s": compile_s, "scheduling": self.scheduling}, "")  # fmt: skip

    def close(self) -> None:
        self.loop.stop()
        self.polled.close()
        self.devices.close()

    # ---- what happens after every tick (servo thread: read, decide, publish) --------------
    def _after_tick(self, snap: LoopSnapshot) -> None:
        self._watch_web_link()
        self._watch_plan(snap)
        if self._publish is not None and self._gate.due(self._signature(snap)):
            self._publish(self.state(snap))

    def _counted(self, sink: EventSink) -> EventSink:
        def post(kind: str, message: str, data: dict[str, Any], role: str) -> None:
            self._changes += 1
            sink(kind, message, data, role)

        return post

    def _signature(self, snap: LoopSnapshot) -> tuple[Any, ...]:
        """Everything in the published state except the tick, the clock and the timing
        figures, cheaply: equal signatures mean a reader would see nothing new."""
        arm, report, plan = self.devices.arm, self.guard.report(), self._plan
        guard = None if report is None else report.signature()
        return (
            self._changes,
            snap.status, snap.mode, snap.speed_level, snap.command_source, snap.command_seq,
            snap.setpoint_q_rad.tobytes(), snap.setpoint_qd_rad_s.tobytes(),
            snap.measured_q_rad.tobytes(),
            arm.initialized, arm.homed, arm.busy, self.arbiter.phase(self.flags()),
            self.arbiter.scan_id, self.arbiter.plan_id, self._operation_error,
            None if plan is None else (plan.status, plan.id), self._plan_progress(),
            self.polled.ptu_state(), self.polled.range_state(), self.polled.ptu_limits_rad,
            guard, self.world.current().version, self._web_link_ok, self.scheduling,
            None if self.devices.sim is None else self.devices.sim.truth()["contacts"],
        )  # fmt: skip

    def _watch_web_link(self) -> None:
        last = self._last_heartbeat_s
        if last is None:
            return
        ok = time.monotonic() - last <= self.cfg.servo.web_link_timeout_s
        if self._web_link_ok and not ok:
            self.loop.command_stop("web_lost")
            self.post_event("web_link_lost", "no heartbeat from the web process; stopping",
                            {"timeout_s": self.cfg.servo.web_link_timeout_s}, "")  # fmt: skip
        elif ok and not self._web_link_ok:
            self.post_event("web_link_restored", "the web process answers again", {}, "")
        self._web_link_ok = ok

    def _watch_plan(self, snap: LoopSnapshot) -> None:
        plan, cmd = self._plan, self._plan_cmd
        if plan is None or cmd is None or plan.status != "executing":
            return
        current = self.loop.current_command()
        if current is not cmd:
            at_goal = float(np.max(np.abs(snap.setpoint_q_rad - cmd.q_goal_rad))) < 1e-6
            if current is None and at_goal:
                self._end_plan("complete", "", 1.0)
            else:
                self._end_plan("aborted", _why(current), None)
            return
        report = self.guard.report()
        fresh = snap.tick > self._plan_tick + 1  # the report is about a tick of this plan
        if fresh and report is not None and report.status is GuardStatus.STOPPED:
            self.loop.command_stop("plan")
            self._end_plan("aborted", f"guard stop: {report.reason}", None)

    def _plan_progress(self) -> float:
        cmd = self._plan_cmd
        if cmd is None:
            return 0.0
        snap = self.loop.snapshot()
        k = trajectory_index(cmd, snap.setpoint_q_rad, self.clock.now(), self.loop.params.dt_s)
        return k / max(1, len(cmd.q_rad) - 1)

    def _end_plan(self, status: str, reason: str, progress: float | None) -> None:
        plan = self._plan
        if plan is None:
            return
        done = self._plan_progress() if progress is None else progress
        self._plan = PlanRun(plan.id, status, done, reason)
        self.guard.set_unmapped_line(None)
        self.arbiter.end_plan(plan.id)
        self.post_event(f"plan_{status}", f"plan {plan.id} {status}" + (f": {reason}" if reason
                        else ""), {"id": plan.id}, "")  # fmt: skip

    def _on_status(self, old: ServoStatus, new: ServoStatus, source: str | None) -> None:
        if new is ServoStatus.STALE:
            self.post_event("watchdog_stop", "command timed out; decelerating",
                            {"source": source}, "")  # fmt: skip
        elif new is ServoStatus.FAULT:
            self.post_event("device_fault", "arm fault; stopped", {"device": "arm"}, "")

    def _device_event(self, kind: str, message: str, data: dict[str, Any]) -> None:
        self.post_event(kind, message, data, "")

    # ---- state ---------------------------------------------------------------------------
    def _timing(self, tick: int) -> dict[str, float]:
        """Tick timing percentiles, refreshed every ``_TIMING_EVERY`` ticks (they cost more
        than the rest of the state together)."""
        if self._timing_cache is None or tick - self._timing_tick >= _TIMING_EVERY:
            self._timing_cache, self._timing_tick = self.loop.stats.summary(), tick
        return self._timing_cache

    def _busy(self) -> bool:
        """Anything moving or running: the arm's setpoint, homing, a scan, a plan."""
        snap = self.loop.snapshot()
        if float(np.max(np.abs(snap.setpoint_qd_rad_s))) > 0.0 or self.devices.arm.busy:
            return True
        return self.arbiter.phase(self.flags()) not in _RESTING_PHASES

    def flags(self) -> ArmFlags:
        arm = self.devices.arm
        return ArmFlags(initialized=arm.initialized, homed=arm.homed)

    def state(self, snap: LoopSnapshot | None = None) -> CoreState:
        snap = snap or self.loop.snapshot()
        arm = self.devices.arm
        world = self.world.current()
        plan = self._plan
        if plan is not None and plan.status == "executing":
            plan = PlanRun(plan.id, plan.status, self._plan_progress(), plan.reason)
        sim = self.devices.sim
        truth = None
        if sim is not None:
            t = sim.truth()
            truth = SimTruth(float(t["true_clearance_m"]), int(t["contacts"]),
                             sim.ptu_emulator.position_rad())  # fmt: skip
        return CoreState(
            pid=os.getpid(),
            started_s=self.started_s,
            phase=self.arbiter.phase(self.flags()).value,
            loop=snap,
            initialized=arm.initialized,
            homed=arm.homed,
            busy=arm.busy,
            operation_error=self._operation_error,
            gripper_m=arm.read_gripper(),
            command_id=self.arbiter.plan_id or 0,
            scan_hold=self.arbiter.scan_id,
            plan=plan,
            ptu=self.polled.ptu_state(),
            ptu_limits_rad=self.polled.ptu_limits_rad,
            ranges=self.polled.range_state(),
            guard=self.guard.report(),
            world_version=world.version,
            world_points=world.n_points,
            timing=self._timing(snap.tick),
            web_link_ok=self._web_link_ok,
            scheduling=self.scheduling,
            sim=truth,
        )

    # ---- requests (from the web process) -------------------------------------------------
    def handle(self, method: str, kwargs: dict[str, Any]) -> Any:
        fn = self._handlers().get(method)
        if fn is None:
            raise BadRequest(f"unknown core request {method!r}")
        if method == "heartbeat":
            return fn(**kwargs)
        try:
            return fn(**kwargs)
        finally:  # the tick after the request publishes what it changed
            self._changes += 1

    def _handlers(self) -> dict[str, Callable[..., Any]]:
        return {
            "heartbeat": self.heartbeat,
            "initialize": self.initialize,
            "home": self.home,
            "velocity": self.velocity,
            "stop": self.stop,
            "set_mode": self.set_mode,
            "set_speed_level": self.loop.set_speed_level,
            "gripper": self.gripper,
            "set_override": self.set_override,
            "set_unmapped": self.set_unmapped,
            "execute": self.execute,
            "begin_scan": self.begin_scan,
            "end_scan": self.end_scan,
            "set_map": self.set_map,
            "ptu_move": self.ptu_move,
            "ptu_read": self.polled.ptu_read,
            "ptu_set_speed": self.polled.ptu_set_speed,
            "ptu_wait_idle": self.polled.ptu_wait_idle,
            "ptu_stop": self.polled.ptu_stop,
            "ranges_read": self.polled.ranges_read,
            "sim": self.sim_request,
        }

    def heartbeat(self) -> None:
        self._last_heartbeat_s = time.monotonic()

    def _check(self, action: Action, source: str) -> None:
        self._refuse_on_arm_fault(action)
        self.arbiter.check(action, source, self.flags())

    def _refuse_on_arm_fault(self, action: Action) -> None:
        """A latched controller fault (hardware/er4u_usb.py) answers every arm command but stop
        and initialize with itself: a typed 503 until a new initialize clears it."""
        fault: DeviceError | None = getattr(self.devices.arm, "fault", None)
        if fault is not None and action not in (Action.STOP, Action.INITIALIZE, Action.PTU):
            raise fault

    def _run_operation(self, action: Action, role: str, fn: Callable[[], None]) -> None:
        self._refuse_on_arm_fault(action)
        self.arbiter.begin_operation(action, role, self.flags())
        self.loop.command_stop(action.value)  # granted: nothing else drives the arm now
        self._operation_error = None
        name = action.value

        def run() -> None:
            try:
                fn()
                self.post_event(name, f"{name} complete", {}, role)
            except Exception as exc:  # a device fault: the arm stays where it is
                self._operation_error = str(exc)
                self.post_event("device_fault", f"{name} failed: {exc}", {"device": "arm"}, role)
            finally:
                self.arbiter.end_operation()

        threading.Thread(target=run, name=f"core-{name}", daemon=True).start()

    def initialize(self, role: str) -> None:
        self._run_operation(Action.INITIALIZE, role, self.devices.arm.initialize)

    def home(self, role: str) -> None:
        # the servo thread re-synchronises itself when the arm is ready again (loop.py)
        self._run_operation(Action.HOME, role, self.devices.arm.home)

    def velocity(
        self,
        mode: str,
        velocity: tuple[float, float, float, float, float],
        hold_s: float | None,
        source: str,
        seq: int = 0,
        frame: str = "base",
    ) -> float:
        self._check(Action.JOG, source)
        jog_frame = JogFrame(frame)
        # the camera frame at the PTU's last reading: "forward" is where the operator looks
        R_cam = None
        if jog_frame is JogFrame.CAMERA:
            pan, tilt = self.polled.ptu_state().value
            R_cam = pose_link3_head(pan, tilt, self.cfg.arm.ptu_mount)[:3, :3]
        cmd = self.loop.command_velocity(
            Mode(mode),
            velocity,
            hold_s=hold_s,
            source=source,
            seq=seq,
            frame=jog_frame,
            R_link3_camera=R_cam,
        )
        return cmd.expires_at_s

    def stop(self, source: str) -> None:
        if self.devices.arm_streams:
            # a controller with a setpoint queue: clear it and hold where the arm is now; the
            # servo then starts again from the measured pose
            self.devices.arm.stop()
            self.loop.request_resync()
        self.loop.command_stop(source)

    def set_mode(self, mode: str) -> None:
        self.loop.set_mode(Mode(mode))

    def gripper(self, opening_m: float, source: str) -> float:
        self._check(Action.GRIPPER, source)
        return self.devices.arm.set_gripper(opening_m)

    def set_override(self, active: bool, by: str) -> None:
        if active:
            self._check(Action.OVERRIDE, by)
        self.guard.set_override(active, by=by)

    def set_unmapped(self, active: bool, by: str) -> None:
        """The held acknowledgement of motion without a scanned map (control/guard.py)."""
        if active:
            self._check(Action.OVERRIDE, by)
        self.guard.set_unmapped(active, by=by)

    def execute(
        self,
        q_rad: np.ndarray[Any, Any],
        plan_id: int,
        unmapped_line: tuple[np.ndarray[Any, Any], np.ndarray[Any, Any]] | None = None,
    ) -> None:
        """Follow a planned trajectory (K, 5); the arbiter holds the ``plan`` phase until it
        completes, is replaced by another command, or the guard stops it. ``unmapped_line``:
        with no map, the start-up line to a safe pose that the guard allows (control/guard.py),
        for this plan only."""
        self.arbiter.begin_plan(plan_id, self.flags())
        if unmapped_line is not None:
            self.guard.set_unmapped_line(*unmapped_line)
        cmd = self.loop.command_trajectory(q_rad, plan_id=plan_id)
        self._plan_cmd, self._plan_tick = cmd, self.loop.snapshot().tick
        self._plan = PlanRun(plan_id, "executing", 0.0, "")

    def begin_scan(self, scan_id: int) -> tuple[float, ...]:
        """Hold the arm for a scan: it must be homed and still. Returns the held setpoint."""
        self._check(Action.SCAN, f"scan:{scan_id}")  # the arbiter's reason comes first
        snap = self.loop.snapshot()
        if float(np.max(np.abs(snap.setpoint_qd_rad_s))) > _AT_REST_RAD_S:
            raise Refused("arm_moving", "the arm is moving: a scan needs it still")
        if self.polled.ptu_fault:
            raise DeviceError("ptu", self.polled.ptu_fault)
        self.arbiter.begin_scan(scan_id, self.flags())
        self.loop.command_stop(f"scan:{scan_id}")
        return tuple(float(v) for v in snap.setpoint_q_rad)

    def end_scan(self, scan_id: int) -> None:
        self.arbiter.end_scan(scan_id)

    def set_map(
        self,
        points_m: np.ndarray[Any, Any],
        map_id: str,
        inflation_m: np.ndarray[Any, Any] | None = None,
        unknown: UnknownSpace | None = None,
    ) -> None:
        """The guard's copy of the active map and each point's uncertainty (the inflation
        kept on top of the margin, mapping/uncertainty.py), and the live map's unknown space
        (its distance field); built off the servo thread, swapped in."""
        self.world.rebuild_async(
            np.asarray(points_m, dtype=np.float64),
            map_id=map_id,
            inflation_m=inflation_m,
            unknown=unknown,
        )

    def ptu_move(self, pan_rad: float, tilt_rad: float, source: str) -> tuple[float, float]:
        self._check(Action.PTU, source)
        return self.polled.ptu_move(pan_rad, tilt_rad)

    def sim_request(self, action: str, **kw: Any) -> Any:
        """Simulation only: scenario and test hooks (core/sim_requests.py)."""
        sim = self.devices.sim
        if sim is None:
            raise Refused("not_simulated", "the rig is not simulated")
        return handle_sim(self, sim, action, kw)


def _why(cmd: object) -> str:
    """Why a plan's trajectory is no longer the loop's command."""
    if isinstance(cmd, StopCommand):
        return f"stopped ({cmd.source})"
    if isinstance(cmd, VelocityCommand):
        return f"a new jog ({cmd.source}) took over"
    if cmd is None:
        return "the command was cleared"
    return f"another command took over ({type(cmd).__name__})"
