"""What the control core publishes every tick: one typed, picklable snapshot (newest wins)."""

from __future__ import annotations

import pickle
from dataclasses import dataclass

from rigconsole.control.guard import GuardReport
from rigconsole.control.loop import LoopSnapshot


@dataclass(frozen=True)
class DeviceState:
    """A polled device's newest reading (PTU angles or range voltages)."""

    value: tuple[float, float]
    t_s: float  # monotonic time of the reading (0.0: never read)
    fault: str | None
    timeouts: int  # driver timeouts since the core started


@dataclass(frozen=True)
class PlanRun:
    """The plan the core executes (or executed last), as the core sees it."""

    id: int
    status: str  # executing | complete | aborted
    progress: float  # 0..1
    reason: str


@dataclass(frozen=True)
class SimTruth:
    true_clearance_m: float
    contacts: int
    ptu_true_rad: tuple[float, float]  # the emulated PTU's true position (the cameras' pose)


@dataclass(frozen=True)
class CoreState:
    pid: int
    started_s: float  # monotonic time the core started
    phase: str  # core/arbiter.py Phase
    loop: LoopSnapshot
    initialized: bool
    homed: bool
    busy: str | None  # initializing | homing
    operation_error: str | None  # why the last initialize/home failed
    gripper_m: float
    command_id: int  # the current command's id (0: none); a trajectory carries its plan id
    scan_hold: int | None  # the scan that holds the arm
    plan: PlanRun | None
    ptu: DeviceState
    ptu_limits_rad: tuple[float, float, float, float]
    ranges: DeviceState
    guard: GuardReport | None
    world_version: int
    world_points: int
    timing: dict[str, float]  # period and compute p50/p99/max (ms), overruns
    web_link_ok: bool  # the web process's heartbeat is fresh
    scheduling: str  # what priority the OS granted the core
    sim: SimTruth | None

    def encode(self) -> bytes:
        return pickle.dumps(self, protocol=pickle.HIGHEST_PROTOCOL)

    @staticmethod
    def decode(payload: bytes) -> CoreState:
        state = pickle.loads(payload)  # from our own core process, through shared memory
        if not isinstance(state, CoreState):
            raise TypeError("not a CoreState")
        return state
