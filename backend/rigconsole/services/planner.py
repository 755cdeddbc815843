"""The plan service (web process): plans on its own worker thread (never the control loop),
keeps plans (memory + SQLite) and saved poses, and has the control core execute a plan.

Execution. ``execute`` refuses a stale plan (made against another world version or map, or
from a configuration the arm has since left) and then hands the sampled trajectory to the core
(``execute``), whose arbiter holds the ``plan`` phase and whose servo loop follows it with the
guard checking every tick. The core decides how the run ends: a new command (stop, jog,
teleop) or a guard stop aborts it (a guard stop also commands a stop, so the arm does not
resume by itself when the obstacle goes); the trajectory finishing at the goal completes it.
A watcher thread here reads that outcome from the core's state and records it.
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

from rigconsole.collision import CapsuleModel, CollisionWorld
from rigconsole.config import ConsoleConfig
from rigconsole.control.servo import ServoParams
from rigconsole.core.arbiter import require_plannable
from rigconsole.core.state import PlanRun
from rigconsole.errors import Conflict, Refused
from rigconsole.planning.checker import Margins, StateChecker
from rigconsole.planning.errors import PlanConflict
from rigconsole.planning.fast import warm_compiled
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
    started_s: float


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
        # the last plan's goal and path: a re-plan to the same goal starts from it (fast.py)
        self._previous: tuple[dict[str, Any], F64] | None = None
        self.params = ServoParams.from_config(rig.cfg.arm, rig.cfg.servo)
        self._closing = threading.Event()
        self._started = threading.Event()  # a run began: the watcher wakes from its idle wait
        self._watcher = threading.Thread(target=self._watch, name="plan-watcher", daemon=True)

    def start(self) -> None:
        """Log every plan a crash interrupted; compile the planner's kernels on its worker
        (never in the control core) and wait: the console serves only once planning is warm."""
        for plan_id in self.store.interrupted:
            self.rig.events.record(
                "plan_interrupted",
                f"plan {plan_id} was interrupted (the console stopped while it ran): aborted",
                data={"id": plan_id},
            )
        self.store.interrupted = []
        self._worker.submit(self._warmup).result(timeout=600)
        self._watcher.start()

    def close(self) -> None:
        self._closing.set()
        self._started.set()
        self._worker.shutdown(wait=False, cancel_futures=True)

    def _warmup(self) -> None:
        warm_planner(self.rig.cfg, self.rig.capsules, self.rig.world.current())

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
        state = self.rig.state()
        require_plannable(state.phase, state.scan_hold)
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
        state = rig.state()
        require_plannable(state.phase, state.scan_hold)
        if self._run is not None:
            raise Refused("plan_executing", f"plan {self._run.entry.id} is executing: stop first")
        snap = rig.snapshot()
        if float(np.max(np.abs(snap.setpoint_qd_rad_s))) > _AT_REST_RAD_S:
            raise Conflict("the arm is moving: plan from rest")
        q_start = snap.setpoint_q_rad.copy()
        known = sorted(self.poses())
        candidates = goal_candidates(goal, rig.kin, self.pose, known)
        future = self._worker.submit(self._plan, goal, q_start, candidates, role)
        return future.result(timeout=rig.cfg.planning.time_budget_s + 30.0)

    def _limits(self) -> Limits:
        p = self.params
        fraction = self.rig.snapshot().speed_fraction
        return Limits(p.v_max_rad_s * fraction, p.a_max_rad_s2 * 0.95, p.dt_s)

    def _plan(self, goal: Goal, q_start: F64, candidates: list[F64], role: str) -> dict[str, Any]:
        rig = self.rig
        world = rig.world.current()
        self._count += 1
        rng = np.random.default_rng(self._count)
        prev = self._previous
        previous = prev[1] if prev is not None and prev[0] == goal.as_dict() else None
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
            previous_rad=previous,
        )
        self._previous = (goal.as_dict(), planned.waypoints_rad)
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
        try:
            rig.viz.show_plan(planned.waypoints_rad)  # ghost arms at the corners, TCP path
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
        if self._run is not None:
            raise Refused("plan_executing", f"plan {self._run.entry.id} is executing")
        self._check_fresh(entry)
        # the core's arbiter decides (homed, no scan, no other plan); the trajectory first, so
        # a refusal leaves the PTU where it is
        # no map: the guard allows only this plan's line to a safe pose (control/guard.py)
        line = (entry.planned.q_start_rad, entry.planned.q_goal_rad)
        rig.core.call("execute", q_rad=entry.planned.timed.q_rad, plan_id=plan_id,
                      unmapped_line=line if entry.summary.get("unmapped_line") else None,
                      sync_state=True)  # fmt: skip
        if entry.ptu_rad is not None:
            rig.ptu_move(*entry.ptu_rad, source=f"plan:{plan_id}")
        entry.status = "executing"
        self._run = _Run(entry, rig.clock.now())
        self._started.set()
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
        self.rig.command_stop("plan")
        self._finish(run, "aborted", reason)
        return True

    def goto(self, goal: Goal, role: str) -> dict[str, Any]:
        """POST /api/robot/goto: plan, then execute at once."""
        summary = self.create(goal, role)
        return self.execute(int(summary["id"]), role)

    # ---- the watcher (reads the core's outcome of the run) ----------------------------------
    def _watch(self) -> None:
        while not self._closing.wait(0.02):
            run = self._run
            if run is None:  # nothing runs: sleep until a run starts (or 1 s passes)
                self._started.wait(1.0)
                self._started.clear()
                continue
            if not self.rig.core.up:  # the core died: nothing drives the arm any more
                self._finish(run, "aborted", "the control core stopped")
                continue
            core_plan = self.rig.state().plan
            mine = core_plan is not None and core_plan.id == run.entry.id
            if mine and core_plan is not None and core_plan.status != "executing":
                self._finish(run, core_plan.status, core_plan.reason, core_plan)

    def _finish(
        self, run: _Run, status: str, reason: str, core_plan: PlanRun | None = None
    ) -> None:
        """Record how a run ended (the core has posted its plan_* event)."""
        with self._lock:
            if self._run is not run:
                return
            self._run = None
        run.entry.status, run.entry.reason = status, reason
        run.entry.progress = 1.0 if status == "complete" else self._progress(run, core_plan)
        with contextlib.suppress(RuntimeError):  # the worker is shutting down
            self._worker.submit(self.store.set_status, run.entry.id, status, reason)

    def _progress(self, run: _Run, core_plan: PlanRun | None = None) -> float:
        if core_plan is None:
            core_plan = self.rig.state().plan
        if core_plan is None or core_plan.id != run.entry.id:
            return run.entry.progress
        return core_plan.progress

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


def warm_planner(cfg: ConsoleConfig, capsules: CapsuleModel, world: CollisionWorld) -> None:
    """Compile (or load from numba's cache) the planner's kernels."""
    checker = StateChecker(
        cfg.arm,
        capsules,
        world,
        margins_for(cfg.guard, cfg.planning),
        cfg.planning.edge_resolution_m,
    )
    checker.valid(np.zeros((2, 5)))
    checker.self_clearance(np.zeros((1, 5)))
    checker.edge_free(np.zeros(5), np.full(5, 0.01))  # the compiled whole-edge check
    warm_compiled(checker)  # the compiled planner's kernels
