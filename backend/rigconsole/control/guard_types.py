"""The collision guard's vocabulary: its status, what one path check found, its report, and the
operator's held switches (override, unmapped motion). Pure: plain data, a clock read."""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from rigconsole.clock import Clock
from rigconsole.hardware.protocols import F64

GuardEvent = Callable[[str, str, dict[str, object]], None]


class GuardStatus(StrEnum):
    CLEAR = "clear"
    SLOWING = "slowing"
    STOPPED = "stopped"  # braking or held: the next step would come too close
    MOVING_AWAY = "moving_away"
    OVERRIDE = "override"
    NO_MAP = "no_map"  # no scanned map: never "clear" (see control/guard.py)
    DISABLED = "disabled"


@dataclass(frozen=True)
class PathCheck:
    """The smallest clearance along a step and its braking path, and where it is."""

    clearance_m: float  # effective minimum over samples: world, and self shifted (see below)
    world_m: float  # the smallest world clearance along the path
    at_next_m: float  # the effective clearance at q_next itself
    true_at_next_m: float  # the plain clearance at q_next (world or self, whichever is less)
    capsule: str | None
    point_m: tuple[float, float, float] | None
    obstacle: str  # "point", "floor", "scene", "self", "none"
    other_capsule: str | None  # for self-collision
    v_link_m_s: float
    stopping_distance_m: float
    samples: int
    uncertainty_m: float = 0.0  # the closest map point's inflation u_i (0 for anything else)
    unknown_next_m: float = math.inf  # q_next's distance to unknown space (inf: not known)


@dataclass(frozen=True)
class GuardReport:
    status: GuardStatus
    clearance_m: float | None  # at the accepted setpoint; None if beyond the horizon
    margin_m: float  # clearance needed ahead at this speed: required + coasting + braking
    required_m: float  # what every sample of the path must keep
    stopping_distance_m: float
    slow_down_m: float
    speed_scale: float
    closest_capsule: str | None
    closest_point_m: tuple[float, float, float] | None
    obstacle: str
    other_capsule: str | None
    override: bool
    override_expires_in_s: float | None
    override_by: str | None
    no_map: bool
    map_points: int
    map_id: str
    map_age_s: float | None
    stops: int
    reason: str
    # the map's uncertainty at the closest map point (its inflation u_i), kept on top of the
    # required clearance; 0 when the closest thing is not a map point
    uncertainty_m: float = 0.0
    unmapped: bool = False  # the operator's acknowledgement of motion without a map
    unmapped_expires_in_s: float | None = None
    unmapped_by: str | None = None
    unmapped_line: bool = False  # a start-up path to a safe pose is being followed
    scene_primitives: int = 0
    # the live map's unknown space: the arm's distance to it (None: no such map) and the cap
    # on speed that it sets by guard.unknown_policy
    unknown_distance_m: float | None = None
    unknown_speed_cap: float = 1.0

    def signature(self) -> tuple[object, ...]:
        """What a reader of the report sees change, without the fields that age with the
        clock (``map_age_s``, the holds' ``expires_in_s``): equal signatures, nothing new."""
        return (self.status, self.clearance_m, self.reason, self.override, self.unmapped,
                self.unmapped_line, self.no_map, self.stops, self.map_id, self.map_points,
                self.speed_scale, self.closest_capsule, self.obstacle)  # fmt: skip


@dataclass(frozen=True)
class Hold:
    active: bool = False
    expires_at_s: float = 0.0
    by: str | None = None


class HeldSwitch:
    """An operator's held acknowledgement (the override, unmapped motion): on while held, off
    when released or ``timeout_s`` after it was last engaged; every change is an event."""

    def __init__(
        self, name: str, what: str, timeout_s: float, clock: Clock, emit: GuardEvent
    ) -> None:
        self.name, self.what, self.timeout_s = name, what, timeout_s
        self.clock, self._emit = clock, emit
        self._hold = Hold()
        self._lock = threading.Lock()

    def set(self, active: bool, by: str) -> None:
        with self._lock:
            was = self._hold.active
            if active:
                self._hold = Hold(True, self.clock.now() + self.timeout_s, by)
            else:
                self._hold = Hold()
        if active and not was:
            self._emit(f"{self.name}_on", f"{self.what} engaged", {"by": by})
        elif not active and was:
            self._emit(f"{self.name}_off", f"{self.what} released", {"by": by})

    def active(self) -> bool:
        """Whether it is held now (lapsing it, with an event, once its time is up)."""
        with self._lock:
            hold = self._hold
            if not (hold.active and self.clock.now() > hold.expires_at_s):
                return hold.active
            self._hold = Hold()
        self._emit(f"{self.name}_expired", f"{self.what} timed out", {"by": hold.by})
        return False

    def snapshot(self) -> Hold:
        with self._lock:
            return self._hold

    def expires_in_s(self) -> float | None:
        hold = self.snapshot()
        return hold.expires_at_s - self.clock.now() if hold.active else None


@dataclass(frozen=True)
class UnmappedLine:
    """A joint-space line the arm may follow without a map (the start-up path to a safe pose):
    a step is on it while q_next lies within ``tolerance_rad`` of the segment and moves along
    it."""

    q_from_rad: F64
    q_to_rad: F64
    tolerance_rad: float

    def contains(self, q_rad: F64) -> bool:
        d = self.q_to_rad - self.q_from_rad
        dd = float(d @ d)
        t = 0.0 if dd <= 1e-18 else min(max(float((q_rad - self.q_from_rad) @ d) / dd, 0.0), 1.0)
        off = q_rad - (self.q_from_rad + t * d)
        return float(np.max(np.abs(off))) <= self.tolerance_rad

    def along(self, qd_rad_s: F64) -> bool:
        """The velocity points along the line (either way), within 2 % of its size."""
        d = self.q_to_rad - self.q_from_rad
        n, v = float(np.linalg.norm(d)), float(np.linalg.norm(qd_rad_s))
        if n <= 1e-12 or v <= 1e-12:
            return True
        perp = qd_rad_s - (float(qd_rad_s @ d) / (n * n)) * d
        return float(np.linalg.norm(perp)) <= 0.02 * v

    def reached(self, q_rad: F64) -> bool:
        return float(np.max(np.abs(q_rad - self.q_to_rad))) <= self.tolerance_rad / 10
