"""The rig as the web process sees it: the control core (a separate process, core/) reached
through :class:`~rigconsole.core.client.CoreClient`, plus what lives on the web side — the event
log, the control lease, the planner's and the 3D view's copy of the collision world, the scan
and plan services. Every motion request goes to the core, whose arbiter decides.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from rigconsole.clock import Clock, MonotonicClock, ScaledClock
from rigconsole.collision import CapsuleModel, UnknownSpace, WorldHolder, WorldSettings
from rigconsole.collision.scene import StaticScene
from rigconsole.config import ConsoleConfig
from rigconsole.control.commands import Mode
from rigconsole.control.lease import ControlLease
from rigconsole.control.loop import LoopSnapshot
from rigconsole.core.client import CoreClient
from rigconsole.core.ports import CorePtu, CoreRanges
from rigconsole.core.state import CoreState
from rigconsole.errors import BadRequest
from rigconsole.hardware.protocols import F64
from rigconsole.kinematics.arm import ArmKinematics
from rigconsole.kinematics.head import pose_base_head
from rigconsole.mapping import ray_kernels
from rigconsole.mapping.sensors import Calibration
from rigconsole.planning.goals import Goal
from rigconsole.services.planner import PlanService
from rigconsole.services.scanner import ScanService
from rigconsole.services.scenario import ScenarioService
from rigconsole.sim.cameras import CameraFaults
from rigconsole.sim.world import SimWorld
from rigconsole.storage.db import EventLog
from rigconsole.storage.scans import ScanStore
from rigconsole.video.figures import VideoFigures
from rigconsole.video.sources import SimScene
from rigconsole.viz.null import NullViz, PlanView

log = logging.getLogger(__name__)

Velocity = tuple[float, float, float, float, float]
COMMAND_REPLY_S = 0.25  # velocity commands come at the gamepad's rate: never block long on one


class RigService:
    def __init__(self, cfg: ConsoleConfig, events: EventLog, clock: Clock) -> None:
        self.cfg = cfg
        self.events = events
        self.clock = clock
        self.kin = ArmKinematics(cfg.arm)
        self.capsules = CapsuleModel(cfg.arm, self.kin)
        g = cfg.guard
        # the planner's and the 3D view's copy of the map (the core keeps the guard's own);
        # the known geometry (guard.scene) is part of both from start-up
        scene = StaticScene.from_primitives(g.scene)
        self.world = WorldHolder(
            WorldSettings(floor_z_m=g.floor_z_m, horizon_m=g.horizon_m, scene=scene)
        )
        self.core = CoreClient(cfg, self._core_event)
        # one operator connection commands at a time (control/lease.py; /ws/teleop)
        self.lease = ControlLease(
            cfg.teleop, clock, lambda kind, msg, data: events.post(kind, msg, data=data)
        )
        self.calibrations = [Calibration(s.table_v, s.table_m) for s in cfg.rig.range.sensors]
        # the simulated world's true geometry, for the 3D view and the simulated cameras
        self.sim_world = SimWorld(cfg.sim.world) if self.simulated else None
        self.camera_faults = CameraFaults()  # simulation: injected by services/scenario.py
        # scans pace on the devices' clock: simulated time in simulation (sim.time_scale; a
        # scenario may change it while it runs, services/scenario.py)
        scan_clock = ScaledClock(cfg.sim.time_scale) if self.simulated else MonotonicClock()
        self.sim_clock = scan_clock if isinstance(scan_clock, ScaledClock) else None
        self.scanner = ScanService(self, ScanStore(events.db), scan_clock)
        self.plans = PlanService(self)
        self.scenario = ScenarioService(self) if self.simulated else None  # /api/sim/
        self.viz: PlanView = NullViz()
        self.video: VideoFigures | None = None

    def _core_event(self, kind: str, message: str, data: dict[str, Any], role: str) -> None:
        self.events.post(kind, message, data=data, role=role or "system")

    # ---- lifecycle -----------------------------------------------------------------------
    def start(self) -> None:
        self.events.record("startup", "rigconsole started", data={"simulated": self.simulated})
        self.core.start()  # its "core_ready" event follows once its kernels are warm
        self.core.on_restart.append(self.scanner.refresh_map)  # a new core gets the map again
        self.world.warmup()
        ray_kernels.warmup()  # the live map's kernels, before the first scan completes
        self.plans.start()  # the planner's kernels compile on its worker thread (waited for)
        self.scanner.load_map()  # the stored active map feeds the guard after a restart

    def close(self) -> None:
        self.scanner.close()
        self.plans.close()
        self.core.close()

    @property
    def simulated(self) -> bool:
        rig = self.cfg.rig  # an emulated arm controller is simulated; a real one is not
        return rig.arm.simulated or "sim" in (rig.ptu.driver, rig.range.driver)

    @property
    def time_scale(self) -> float:
        """Simulated seconds per real second now (1 on a real rig)."""
        return self.sim_clock.time_scale if self.sim_clock is not None else 1.0

    # ---- state ---------------------------------------------------------------------------
    def state(self) -> CoreState:
        return self.core.state()

    def snapshot(self) -> LoopSnapshot:
        return self.core.state().loop

    @property
    def scan_hold(self) -> int | None:
        """The scan the arbiter holds the arm and PTU for, as the core last published."""
        return self.core.state().scan_hold

    @property
    def mode(self) -> Mode:
        return self.core.state().loop.mode

    @property
    def ptu_limits_rad(self) -> tuple[float, float, float, float]:
        return self.core.state().ptu_limits_rad

    def distances_m(self, voltages_v: tuple[float, ...]) -> list[float]:
        """Calibrated distances; NaN where the reading is outside the sensor's range."""
        out = []
        for cal, v in zip(self.calibrations, voltages_v, strict=False):
            d = cal.distance_m(v)
            out.append(float("nan") if d is None else d)
        return out

    def sim_scene(self) -> SimScene | None:
        """The simulated cameras' scene: the true world, the arm, and the head's true pose
        from the core's state (the emulated PTU's position, the measured joints)."""
        world = self.sim_world
        if world is None:
            return None

        def head_pose() -> tuple[F64, F64]:
            state = self.core.state()
            q = np.asarray(state.loop.measured_q_rad, dtype=np.float64)
            pan, tilt = state.sim.ptu_true_rad if state.sim is not None else state.ptu.value
            return pose_base_head(self.kin, q, pan, tilt, self.cfg.arm.ptu_mount), q

        return SimScene(world, self.capsules, head_pose, self.camera_faults)

    def set_map(
        self,
        points_m: F64,
        map_id: str,
        inflation_m: F64 | None = None,
        *,
        wait: bool = False,
        unknown: UnknownSpace | None = None,
    ) -> None:
        """The active map to both copies: the core's (the guard's) and the web process's (the
        planner's and the 3D view's), each built off its control thread. ``wait``: return
        once the web copy is built (tests, scripted scenarios). ``unknown``: the live map's
        unknown space (the guard's distance-to-unknown field is built from it, off the loop)."""
        if wait:
            self.world.rebuild(points_m, map_id=map_id, inflation_m=inflation_m, unknown=unknown)
        else:
            self.world.rebuild_async(
                points_m, map_id=map_id, inflation_m=inflation_m, unknown=unknown
            )
        self.core.call("set_map", points_m=points_m, map_id=map_id, inflation_m=inflation_m,
                       unknown=unknown, reply_timeout_s=30.0)  # fmt: skip

    def ptu_port(self, source: str) -> CorePtu:
        return CorePtu(self.core, source)

    def range_port(self) -> CoreRanges:
        return CoreRanges(self.core)

    # ---- long operations (run in the core; state().busy shows them) ----------------------
    def initialize(self, role: str) -> None:
        self.events.record("initialize", "initialize requested", role=role)
        self.core.call("initialize", role=role, sync_state=True)

    def home(self, role: str) -> None:
        self.core.call("home", role=role, sync_state=True)
        self.events.record("home", "homing requested", role=role)

    # ---- motion --------------------------------------------------------------------------
    def jog(self, mode: Mode, velocity: Velocity, duration_s: float, frame: str = "base") -> float:
        if duration_s > self.cfg.servo.max_jog_duration_s:
            raise BadRequest(
                f"duration_s is at most {self.cfg.servo.max_jog_duration_s}", field="duration_s"
            )
        return float(self.velocity(mode, velocity, hold_s=duration_s, source="api", frame=frame))

    def velocity(
        self,
        mode: Mode,
        velocity: Velocity,
        *,
        hold_s: float | None,
        source: str,
        seq: int = 0,
        frame: str = "base",
    ) -> float:
        """A velocity command (REST jog: ``hold_s``; teleop: None, the watchdog timeout)."""
        # answered on the core's reader thread in well under a millisecond; a core that does
        # not answer in COMMAND_REPLY_S is as good as gone (the watchdog stops the arm anyway)
        expires: float = self.core.call("velocity", mode=mode.value, velocity=velocity,
                                        hold_s=hold_s, source=source, seq=seq, frame=frame,
                                        reply_timeout_s=COMMAND_REPLY_S)  # fmt: skip
        return expires

    def command_stop(self, source: str) -> None:
        self.core.call("stop", source=source, sync_state=True)

    def set_mode(self, mode: Mode) -> None:
        self.core.call("set_mode", mode=mode.value, sync_state=True)

    def set_speed_level(self, level: int) -> int:
        got: int = self.core.call("set_speed_level", level=level, sync_state=True)
        return got

    def goto(self, q_goal_rad: np.ndarray[Any, Any], label: str, role: str) -> dict[str, Any]:
        """Plan, then execute (services/planner.py): a collision-free path, under the guard.
        ``label`` names a pose when the goal is one. Returns the plan's summary."""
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
        self.core.call("set_override", active=active, by=role, sync_state=True)

    def set_unmapped(self, active: bool, role: str) -> None:
        """The held acknowledgement of motion without a scanned map (control/guard.py)."""
        self.core.call("set_unmapped", active=active, by=role, sync_state=True)

    def stop(self, role: str) -> None:
        self.command_stop("api")
        self.events.record("stop", "stop requested", role=role)

    def gripper(self, opening_m: float) -> float:
        sent: float = self.core.call("gripper", opening_m=opening_m, source="api")
        return sent

    def ptu_move(self, pan_rad: float, tilt_rad: float, source: str = "api") -> tuple[float, float]:
        return self.ptu_port(source).move_to(pan_rad, tilt_rad)
