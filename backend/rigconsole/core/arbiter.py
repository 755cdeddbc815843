"""The motion arbiter: the one state machine that decides whether the arm or the PTU may move
now, and for whom. Every motion source asks it — REST (jog, goto, home, initialize, gripper,
PUT /api/ptu), /ws/teleop (gamepad, head-tracked PTU), scans and plan execution — so a refusal
has one typed reason everywhere (:class:`rigconsole.errors.Refused`: 409 on REST, the same code
on the WebSocket).

Phases (derived from the arbiter's own state and the arm's flags)::

    warming_up -> not_initialized -> initializing -> not_homed -> homing -> idle
                                                                    idle <-> scan_hold
                                                                    idle <-> plan

- ``stop`` is always allowed, in every phase.
- ``warming_up``: the compiled kernels are not ready; nothing moves.
- ``initializing`` / ``homing``: the controller runs its sequence; nothing else moves the arm
  (the PTU may move: it does not depend on the arm). Homing ends in the servo thread, which
  takes the measured pose as its setpoint (control/loop.py), so no stale setpoint survives it.
- ``scan_hold``: the arm is held still and the PTU belongs to the scan; everything else that
  would move either is refused with ``scan_running``.
- ``plan``: a plan is executing. A jog, goto or teleop command takes over (and so aborts it:
  the newest command wins, as before); another plan, a scan or homing is refused.

Check and transition happen under one lock (``begin_*``), so two requests cannot both pass.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from enum import StrEnum

from rigconsole.errors import Refused


class Phase(StrEnum):
    WARMING_UP = "warming_up"
    NOT_INITIALIZED = "not_initialized"
    INITIALIZING = "initializing"
    NOT_HOMED = "not_homed"
    HOMING = "homing"
    IDLE = "idle"
    SCAN_HOLD = "scan_hold"
    PLAN = "plan"


class Action(StrEnum):
    STOP = "stop"
    INITIALIZE = "initialize"
    HOME = "home"
    JOG = "jog"  # REST jog or a gamepad command (velocity)
    GOTO = "goto"  # execute a planned trajectory (goto, plan execute)
    GRIPPER = "gripper"
    PTU = "ptu"  # PUT /api/ptu, head tracking, a plan's camera goal
    SCAN = "scan"  # start a scan (then the hold)
    OVERRIDE = "override"  # collision override / unmapped acknowledgement


@dataclass(frozen=True)
class ArmFlags:
    initialized: bool
    homed: bool


_NEEDS_HOMED = {Action.JOG, Action.GOTO, Action.GRIPPER, Action.SCAN, Action.OVERRIDE}


class MotionArbiter:
    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._warm = False
        self._operation: Phase | None = None  # INITIALIZING or HOMING while one runs
        self._scan_id: int | None = None
        self._plan_id: int | None = None

    # ---- the phase ---------------------------------------------------------------------------
    def phase(self, arm: ArmFlags) -> Phase:
        with self._lock:
            return self._phase(arm)

    def _phase(self, arm: ArmFlags) -> Phase:
        if not self._warm:
            return Phase.WARMING_UP
        if self._operation is not None:
            return self._operation
        if not arm.initialized:
            return Phase.NOT_INITIALIZED
        if not arm.homed:
            return Phase.NOT_HOMED
        if self._scan_id is not None:
            return Phase.SCAN_HOLD
        if self._plan_id is not None:
            return Phase.PLAN
        return Phase.IDLE

    @property
    def scan_id(self) -> int | None:
        return self._scan_id

    @property
    def plan_id(self) -> int | None:
        return self._plan_id

    # ---- the rule ----------------------------------------------------------------------------
    def check(self, action: Action, source: str, arm: ArmFlags) -> None:
        """Raise :class:`Refused` if ``source`` may not do ``action`` now."""
        with self._lock:
            self._check(action, source, arm)

    def _check(self, action: Action, source: str, arm: ArmFlags) -> None:
        if action is Action.STOP:
            return
        phase = self._phase(arm)
        if phase is Phase.WARMING_UP:
            raise Refused("warming_up", "the control core is compiling its kernels: wait")
        if phase in (Phase.INITIALIZING, Phase.HOMING):
            if action is Action.PTU:
                return
            raise Refused(phase.value, f"the arm is {phase.value}: wait until it finishes")
        if phase is Phase.SCAN_HOLD:
            if action is Action.PTU and source == f"scan:{self._scan_id}":
                return
            raise Refused(
                "scan_running", f"scan {self._scan_id} is running: the arm and PTU are held"
            )
        if action is Action.INITIALIZE:
            return
        if action is Action.PTU:
            return
        if not arm.initialized:
            raise Refused(
                "not_initialized", "the arm is not initialized: POST /api/robot/initialize first"
            )
        if action is Action.HOME:
            if phase is Phase.PLAN:
                raise Refused("plan_executing", f"plan {self._plan_id} is executing: stop first")
            return
        if action in _NEEDS_HOMED and not arm.homed:
            raise Refused("not_homed", "the arm is not homed: POST /api/robot/home first")
        if phase is Phase.PLAN and action in (Action.GOTO, Action.SCAN):
            raise Refused("plan_executing", f"plan {self._plan_id} is executing: stop first")

    # ---- transitions (check and set under one lock) ------------------------------------------
    def set_warm(self) -> None:
        with self._lock:
            self._warm = True

    def begin_operation(self, action: Action, source: str, arm: ArmFlags) -> None:
        """Start initializing or homing (the caller runs the sequence, then ``end_operation``)."""
        with self._lock:
            self._check(action, source, arm)
            self._plan_id = None
            self._operation = Phase.HOMING if action is Action.HOME else Phase.INITIALIZING

    def end_operation(self) -> None:
        with self._lock:
            self._operation = None

    def begin_scan(self, scan_id: int, arm: ArmFlags) -> None:
        with self._lock:
            self._check(Action.SCAN, f"scan:{scan_id}", arm)
            self._scan_id = scan_id

    def end_scan(self, scan_id: int) -> None:
        with self._lock:
            if self._scan_id == scan_id:
                self._scan_id = None

    def begin_plan(self, plan_id: int, arm: ArmFlags) -> None:
        with self._lock:
            self._check(Action.GOTO, f"plan:{plan_id}", arm)
            self._plan_id = plan_id

    def end_plan(self, plan_id: int | None = None) -> None:
        with self._lock:
            if plan_id is None or self._plan_id == plan_id:
                self._plan_id = None

    def reset(self) -> None:
        """Forget holds and plans (the core restarts, or the web link is lost)."""
        with self._lock:
            self._scan_id = None
            self._plan_id = None


def require_plannable(phase: str, scan_id: int | None) -> None:
    """Planning (in the web process) starts from the arm's configuration: refuse, with the
    arbiter's own codes, unless the arm is homed and idle (or a plan runs: it may be replaced
    only through a stop, which ``begin_plan`` enforces when the new plan executes)."""
    if phase in (Phase.IDLE, Phase.PLAN):
        return
    if phase == Phase.SCAN_HOLD:
        raise Refused("scan_running", f"scan {scan_id} is running: the arm and PTU are held")
    if phase == Phase.WARMING_UP:
        raise Refused("warming_up", "the control core is compiling its kernels: wait")
    if phase in (Phase.INITIALIZING, Phase.HOMING):
        raise Refused(phase, f"the arm is {phase}: wait until it finishes")
    if phase == Phase.NOT_INITIALIZED:
        raise Refused(
            "not_initialized", "the arm is not initialized: POST /api/robot/initialize first"
        )
    if phase == Phase.NOT_HOMED:
        raise Refused("not_homed", "the arm is not homed: POST /api/robot/home first")
    raise Refused(phase, f"the control core is {phase}")
