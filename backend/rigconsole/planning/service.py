"""The plan service on the rig: plans on its own worker thread (never the control loop), keeps
plans (memory + SQLite) and saved poses, and executes a plan through the servo loop.

Execution. ``execute`` refuses a stale plan (made against another world version or map, or
from a configuration the arm has since left) and then hands the sampled trajectory to the
servo loop as a :class:`TrajectoryCommand`; the guard checks every tick as always. A tick hook
watches the run: a new command in the loop (stop, jog, teleop, goto) or a guard stop aborts
it (a guard stop also commands a stop, so the arm does not resume by itself when the obstacle
goes); the command finishing at the goal completes it. The hook only reads and posts: database
writes and the 3D view run on the worker thread.
"""

from __future__ import annotations

import contextlib
import logging
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from rigconsole.control.commands import StopCommand, TrajectoryCommand, VelocityCommand
from rigconsole.control.guard import GuardStatus
from rigconsole.control.loop import LoopSnapshot
from rigconsole.control.servo import trajectory_index
from rigconsole.errors import Conflict
from rigconsole.planning.checker import Margins, StateChecker
from rigconsole.planning.errors import PlanConflict
from rigconsole.planning.goals import Goal, goal_candidates, ptu_goal
from rigconsole.planning.planner import Limits, Planned, margins_for, path_clearance, plan_motion
from rigconsole.storage.plans import PlanStore

if TYPE_CHECKING:
    from rigconsole.rig import RigService

F64 = NDArray[np.float64]
log = logging.getLogger(__name__)
_KEEP_IN_MEMORY = 20
_AT_REST_RAD_S = 1e-3
_TCP_PATH_POINTS = 100


@dataclass
class _Entry:
    id: int
    planned: Planned
    summary: dict[str, Any]
    world_version: int
    map_id: str
    ptu_rad: tuple[float, float] | None
    status: str = "planned"
    reason: str = ""
    progress: float = 0.0  # where a finished run ended, 0..1


@dataclass
class _Run:
    entry: _Entry
    command: TrajectoryCommand
    started_s: float
    start_tick: int


class PlanService:
    def __init__(self, rig: RigService) -> None:
        self.rig = rig
        self.store = PlanStore(rig.events.db)
        self._worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="planner")
        self._lock = threading.Lock()
        self._plans: dict[int, _Entry] = {}
        self._run: _Run | None = None
        self._last: _Entry | None = None
        self._count = 0
        rig.loop.hooks.append(self._on_tick)

    def start(self) -> None:
        """Compile the planner's kernels on the worker, off the control loop."""
        self._worker.submit(self._warmup)

    def close(self) -> None:
        self._worker.shutdown(wait=False, cancel_futures=True)

    def _warmup(self) -> None:
        world = self.rig.world.current()
        checker = StateChecker(
            self.rig.cfg.arm,
            self.rig.capsules,
            world,
            self._margins(),
            self.rig.cfg.planning.edge_resolution_m,
        )
        checker.valid(np.zeros((2, 5)))
        checker.self_clearance(np.zeros((1, 5)))
        checker.edge_free(np.zeros(5), np.full(5, 0.01))  # the compiled whole-edge check

    def _margins(self) -> Margins:
        return margins_for(self.rig.cfg.guard, self.rig.cfg.planning)

    # ---- poses ------------------------------------------------------------------------------
    def pose(self, name: str) -> list[float] | None:
        cfg_poses = self.rig.cfg.arm.named_poses
        return list(cfg_poses[name]) if name in cfg_poses else self.store.pose(name)

    def poses(self) -> dict[str, dict[str, Any]]:
        out = {
            n: {"q_rad": list(q), "source": "config"}
            for n, q in self.rig.cfg.arm.named_poses.items()
        }
        for n, q in self.store.poses().items():
            out[n] = {"q_rad": q, "source": "saved"}
        return out

    def save_pose(self, name: str, role: str) -> list[float]:
        if name in self.rig.cfg.arm.named_poses:
            raise Conflict(f"{name!r} is a configured pose; choose another name")
        self.rig._require_ready()
        q = [float(v) for v in self.rig.snapshot().measured_q_rad]
        self.store.save_pose(name, q, role)
        self.rig.events.record("pose_saved", f"pose {name!r} saved", role=role, data={"q_rad": q})
        return q

    def delete_pose(self, name: str) -> bool:
        if name in self.rig.cfg.arm.named_poses:
            raise Conflict(f"{name!r} is a configured pose and cannot be deleted")
        return self.store.delete_pose(name)

    # ---- planning ---------------------------------------------------------------------------
    def create(self, goal: Goal, role: str) -> dict[str, Any]:
        """Plan from the current configuration to ``goal`` on the worker; returns the summary."""
        rig = self.rig
        rig._require_ready()
        if self._run is not None:
            raise Conflict(f"plan {self._run.entry.id} is executing: stop it first")
        snap = rig.snapshot()
        if float(np.max(np.abs(snap.setpoint_qd_rad_s))) > _AT_REST_RAD_S:
            raise Conflict("the arm is moving: plan from rest")
        q_start = snap.setpoint_q_rad.copy()
        known = sorted(self.poses())
        candidates = goal_candidates(goal, rig.kin, self.pose, known)
        future = self._worker.submit(self._plan, goal, q_start, candidates, role)
        return future.result(timeout=rig.cfg.planning.time_budget_s + 30.0)

    def _limits(self) -> Limits:
        p = self.rig.loop.params
        fraction = self.rig.loop.speed_fraction
        return Limits(p.v_max_rad_s * fraction, p.a_max_rad_s2 * 0.95, p.dt_s)

    def _plan(self, goal: Goal, q_start: F64, candidates: list[F64], role: str) -> dict[str, Any]:
        rig = self.rig
        world = rig.world.current()
        self._count += 1
        rng = np.random.default_rng(self._count)
        planned = plan_motion(
            rig.cfg.arm,
            rig.cfg.guard,
            rig.cfg.planning,
            rig.capsules,
            world,
            q_start,
            candidates,
            self._limits(),
            rng=rng,
            goal_label=goal.label,
            kin=rig.kin,
            safe_without_map=goal.pose is not None
            and goal.pose in rig.cfg.guard.safe_without_map_poses,
        )
        ptu = ptu_goal(goal, rig.kin, planned.q_goal_rad, rig.cfg.arm.ptu_mount, rig.ptu_limits_rad)
        checker = StateChecker(
            rig.cfg.arm, rig.capsules, world, planned.margins, rig.cfg.planning.edge_resolution_m
        )
        summary = self._summary(planned, checker, world.version, world.map_id, world.n_points)
        summary["goal"] = goal.as_dict()
        summary["unmapped_line"] = world.n_points == 0  # the start-up line to a safe pose
        summary["ptu_goal_rad"] = list(ptu) if ptu else None
        wps = [[float(v) for v in q] for q in planned.waypoints_rad]
        plan_id = self.store.add(role, "planned", goal.as_dict(), summary, wps)
        summary["id"] = plan_id
        entry = _Entry(plan_id, planned, summary, world.version, world.map_id, ptu)
        with self._lock:
            self._plans[plan_id] = entry
            for old in sorted(self._plans)[:-_KEEP_IN_MEMORY]:
                del self._plans[old]
            self._last = entry
        rig.events.post(
            "plan_created",
            f"plan {plan_id} to the {goal.label}",
            role=role,
            data={"id": plan_id, "duration_s": planned.duration_s},
        )
        viz = getattr(rig, "viz", None)
        if viz is not None:
            try:
                viz.show_plan(planned.waypoints_rad)  # ghost arms at the corners, TCP path
            except Exception:  # the 3D view is a convenience: never fail a plan for it
                log.exception("viz.show_plan failed")
        return self.describe(entry)

    def _summary(
        self, planned: Planned, checker: StateChecker, version: int, map_id: str, n_points: int
    ) -> dict[str, Any]:
        clear = path_clearance(checker, planned.waypoints_rad)
        tcp = self.rig.kin.tcp_m(planned.timed.q_rad)
        step = max(1, len(tcp) // _TCP_PATH_POINTS)
        return {
            "q_start_rad": [float(v) for v in planned.q_start_rad],
            "q_goal_rad": [float(v) for v in planned.q_goal_rad],
            "waypoints_rad": [[float(v) for v in q] for q in planned.waypoints_rad],
            "raw_waypoint_count": len(planned.raw_waypoints_rad),
            "duration_s": planned.duration_s,
            "path_length_rad": planned.length_rad,
            "raw_path_length_rad": planned.raw_length_rad,
            "tcp_path_length_m": float(np.sum(np.linalg.norm(np.diff(tcp, axis=0), axis=1))),
            "tcp_path_m": [[float(v) for v in p] for p in np.vstack([tcp[::step], tcp[-1:]])],
            **clear,
            "margin_m": planned.margins.world_m,
            "self_margin_m": planned.margins.self_m,
            "planning_time_ms": planned.planning_time_s * 1000,
            "world_version": version,
            "map_id": map_id,
            "map_points": n_points,
            "tried": planned.tried,
        }

    # ---- reading ----------------------------------------------------------------------------
    def describe(self, entry: _Entry) -> dict[str, Any]:
        return {**entry.summary, "id": entry.id, "status": entry.status, "reason": entry.reason}

    def get(self, plan_id: int) -> dict[str, Any] | None:
        entry = self._plans.get(plan_id)
        if entry is not None:
            return self.describe(entry)
        row = self.store.get(plan_id)
        if row is None:
            return None
        return {
            **row.summary,
            "id": row.id,
            "status": row.status,
            "reason": row.reason,
            "executable": False,
        }

    def recent(self) -> list[dict[str, Any]]:
        return [
            {
                "id": r.id,
                "status": r.status,
                "reason": r.reason,
                "goal": r.goal,
                "duration_s": r.summary.get("duration_s"),
            }
            for r in self.store.recent()
        ]

    # ---- execution --------------------------------------------------------------------------
    def execute(self, plan_id: int, role: str) -> dict[str, Any]:
        rig = self.rig
        entry = self._plans.get(plan_id)
        if entry is None:
            if self.store.get(plan_id) is None:
                raise LookupError(f"no plan {plan_id}")
            raise PlanConflict("stale", f"plan {plan_id} is from before a restart: plan again")
        if entry.status != "planned":
            raise PlanConflict("used", f"plan {plan_id} is {entry.status}: plan again")
        rig._require_ready()
        scanner = getattr(rig, "scanner", None)
        if scanner is not None and scanner.active is not None:
            raise Conflict(f"scan {scanner.active} is running: the arm is held still")
        if self._run is not None:
            raise Conflict(f"plan {self._run.entry.id} is executing")
        self._check_fresh(entry)
        if entry.ptu_rad is not None:
            rig.ptu_move(*entry.ptu_rad)
        if entry.summary.get("unmapped_line"):  # no map: the guard follows only this line
            rig.guard.set_unmapped_line(entry.planned.q_start_rad, entry.planned.q_goal_rad)
        cmd = rig.loop.command_trajectory(entry.planned.timed.q_rad, plan_id=plan_id)
        entry.status = "executing"
        self._run = _Run(entry, cmd, rig.clock.now(), rig.snapshot().tick)
        self.store.set_status(plan_id, "executing")
        rig.events.record(
            "plan_execute", f"executing plan {plan_id}", role=role, data={"id": plan_id}
        )
        return self.describe(entry)

    def _check_fresh(self, entry: _Entry) -> None:
        world = self.rig.world.current()
        if (world.version, world.map_id) != (entry.world_version, entry.map_id):
            raise PlanConflict(
                "stale_map",
                f"plan {entry.id} was made against map version "
                f"{entry.world_version} ({entry.map_id or 'no map'}); the map is now version "
                f"{world.version} ({world.map_id or 'no map'}): plan again",
                details={"plan_world_version": entry.world_version, "world_version": world.version},
            )
        snap = self.rig.snapshot()
        off = np.abs(snap.setpoint_q_rad - entry.planned.q_start_rad)
        tol = self.rig.cfg.planning.start_tolerance_rad
        moving = float(np.max(np.abs(snap.setpoint_qd_rad_s))) > _AT_REST_RAD_S
        if moving or float(np.max(off)) > tol:
            j = int(np.argmax(off))
            raise PlanConflict(
                "moved",
                f"the arm has left the plan's start ({self.rig.kin.joint_names[j]} is "
                f"{float(off[j]):.3f} rad away{', and moving' if moving else ''}): plan again",
                details={"joint": self.rig.kin.joint_names[j], "offset_rad": float(off[j])},
            )

    def abort(self, reason: str) -> bool:
        """Stop a running plan (deadman released, connection lost, ...). True if one ran."""
        run = self._run
        if run is None:
            return False
        self.rig.loop.command_stop("plan")
        self._finish(run, "aborted", reason)
        return True

    def goto(self, goal: Goal, role: str) -> dict[str, Any]:
        """POST /api/robot/goto: plan, then execute at once."""
        summary = self.create(goal, role)
        return self.execute(int(summary["id"]), role)

    # ---- the tick hook (control thread: read, decide, post) -----------------------------------
    def _on_tick(self, snap: LoopSnapshot) -> None:
        run = self._run
        if run is None:
            return
        cmd = self.rig.loop.current_command()
        if cmd is not run.command:
            goal = run.command.q_goal_rad
            at_goal = float(np.max(np.abs(snap.setpoint_q_rad - goal))) < 1e-6
            if cmd is None and at_goal:
                self._finish(run, "complete", "")
            else:
                self._finish(run, "aborted", _why(cmd))
            return
        report = self.rig.guard.report()
        fresh = snap.tick > run.start_tick + 1  # the report is about a tick of this plan
        if fresh and report is not None and report.status is GuardStatus.STOPPED:
            self.rig.loop.command_stop("plan")
            self._finish(run, "aborted", f"guard stop: {report.reason}")

    def _finish(self, run: _Run, status: str, reason: str) -> None:
        with self._lock:
            if self._run is not run:
                return
            self._run = None
        if run.entry.summary.get("unmapped_line"):
            self.rig.guard.set_unmapped_line(None)
        run.entry.status, run.entry.reason = status, reason
        run.entry.progress = 1.0 if status == "complete" else self._progress(run)
        self.rig.events.post(
            f"plan_{status}",
            f"plan {run.entry.id} {status}" + (f": {reason}" if reason else ""),
            data={"id": run.entry.id},
        )
        with contextlib.suppress(RuntimeError):  # the worker is shutting down
            self._worker.submit(self.store.set_status, run.entry.id, status, reason)

    def _progress(self, run: _Run) -> float:
        snap = self.rig.snapshot()
        k = trajectory_index(
            run.command, snap.setpoint_q_rad, self.rig.clock.now(), self.rig.loop.params.dt_s
        )
        return k / max(1, len(run.command.q_rad) - 1)

    def state(self) -> dict[str, Any] | None:
        """The state's "plan" key: the running or last plan, or None."""
        run = self._run
        entry = run.entry if run is not None else self._last
        if entry is None:
            return None
        progress = self._progress(run) if run is not None else entry.progress
        return {
            "id": entry.id,
            "status": entry.status,
            "progress": progress,
            "duration_s": entry.planned.duration_s,
            "reason": entry.reason,
            "elapsed_s": self.rig.clock.now() - run.started_s if run else None,
        }


def _why(cmd: object) -> str:
    if isinstance(cmd, StopCommand):
        return f"stopped ({cmd.source})"
    if isinstance(cmd, VelocityCommand):
        return f"a new jog ({cmd.source}) took over"
    if cmd is None:
        return "the command was cleared"
    return f"another command took over ({type(cmd).__name__})"
