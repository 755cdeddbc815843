"""The collision guard: every control tick, before a setpoint is sent, it checks the *next*
setpoint and the path the arm would take to brake from it.

Why this shape. The old system checked the current pose and could be defeated by nudging: each
nudge moved a little before the stop. MoveIt Servo checks the current state at 10 Hz against
fixed thresholds. Here a step is accepted only if the whole path the arm could still take keeps
every capsule outside the required clearance: the step q_now -> q_next, then ``latency_s`` of
coasting (the real arm trails its setpoint), then braking at the configured deceleration.

The servo's limiter brakes every joint with one common scale, so coasting and braking follow the
straight joint-space segment from q_next to q_stop = q_next + qd_next * (latency_s + T / 2),
T = max_j |qd_j| / a_j, and that segment is what is checked, sampled so that no capsule point
moves more than ``sweep_resolution_m`` between samples (so a thin obstacle cannot be tunnelled,
and the clearance between two samples is at least the smaller one minus half the resolution).
Every sample must keep

    required_m = base_margin_m + sweep_resolution_m / 2

The margin grows with speed through the path: at speed v the arm needs, in its direction of
motion, about v * latency_s + v^2 / (2 a) more room than at rest (reported as ``margin_m``),
while a tangential motion keeps its clearance along the path and is not stopped. Since every
accepted state carries a verified braking path, braking is always possible and always safe:
the invariant is that the arm can stop outside the base margin, whatever it is commanded next.

The decision, with c_path the smallest clearance along step + braking path:

- c_path >= required + slow_down: clear, full speed;
- else, if the whole path stays farther than the current clearance (by ``away_tolerance_m``),
  the step moves away and is allowed at full speed, wherever the arm is (so it can steer out);
- required <= c_path < required + slow_down: slowing; the desired velocity is scaled by
  s = (c_path - required) / slow_down, a linear ramp from full speed at the band's outer edge
  down to ``min_slow_scale`` near the required clearance (speed proportional to the remaining
  distance: an exponential approach with time constant slow_down / v), re-proposed under the
  acceleration limit and re-checked; the hard check below still decides at the edge;
- otherwise: brake at full deceleration ("stopped").

The direction matters by construction: moving tangentially keeps c_path near the current
clearance and is not stopped; moving in stops early in proportion to the speed. Self-collision
(the gripper against the base, the PTU head, the upper arm) enters c_path the same way.

What the clearance is measured against. The known geometry — the floor and the static scene
from config (collision/scene.py, exact analytic primitives) — is in every world, map or no map.
The scanned map is a *sample* of the surfaces: between the points, and across the sensor's
beam, the surface is closer than the nearest point. So each map point p_i carries its
uncertainty u_i, and its clearance to a capsule (axis S, radius r) is

    c_i = |p_i - S| - r - u_i,    u_i = g_i + k * sigma_i + rho_i * tan(beam_half_angle)

with g_i the local sampling gap (collision/gaps.py: the largest nearest-neighbour distance
over the direction bins around p_i, measured at map build time: a sparse or thinned map has
larger g_i), sigma_i the range sensor's 1-sigma distance error at p_i's range rho_i (the
output noise ``range_noise_v`` through the calibration curve's slope), k = ``range_sigmas``
(mapping/uncertainty.py). Every sample of the path must keep ``required_m`` from every c_i,
the floor and the scene; the override lowers ``required_m`` to ``override_min_clearance_m +
sweep_resolution_m / 2`` but never removes u_i, so under override the true clearance stays
>= 0 wherever the map samples the surface at its gap g_i. ``GET /api/guard`` reports u_i of
the closest point as ``uncertainty_m``.

No map. With no scanned map (``world.n_points == 0``) the status is ``no_map``, never
``clear``: nothing is known about the space around the arm beyond the known geometry, so a
step is accepted only (at ``no_map_speed_fraction``, and under the checks above against the
known geometry) if

- the operator holds the unmapped acknowledgement (``set_unmapped``: explicit, logged,
  lapsing after ``unmapped_timeout_s``), or
- it lies on the start-up line to a safe pose (``set_unmapped_line``: a named pose in
  ``safe_without_map_poses`` reached along its joint-space line, planning/planner.py), or
- it is a retreat from the known geometry: inside its slow-down band (c_now < required +
  slow_down), the whole path gains clearance (as "moving away" above).

Anything else brakes and holds.

Unknown space. With a live map (mapping/livemap.py) the world also carries the distance to
never-observed space (collision/unknown.py: a field built off the loop, a lower bound of the
true distance, looked up in the tick at the accepted setpoint). By ``unknown_policy``:
"slow" (default) caps the speed like ``no_map_speed_fraction`` at unknown space, grading it
linearly up to full speed at ``unknown_caution_m``; "hold" also holds the arm at unknown space
(any step that does not gain distance from it brakes) unless the unmapped acknowledgement is
held. The cap only ever lowers the speed: every check above still decides. A map of points
only (an import, ``mapping.live = false``) has no unknown field and is guarded as before.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from rigconsole.clock import Clock
from rigconsole.collision import CapsuleModel, CollisionWorld, WorldHolder
from rigconsole.collision.self_fast import self_clearance_batch
from rigconsole.config import GuardConfig
from rigconsole.control.guard_types import (
    GuardEvent,
    GuardReport,
    GuardStatus,
    HeldSwitch,
    PathCheck,
    UnmappedLine,
)
from rigconsole.control.servo import ServoParams, ServoState, propose
from rigconsole.hardware.protocols import F64

__all__ = ["CollisionGuard", "GuardReport", "GuardStatus", "PathCheck", "empty_world_for"]
_MAX_SAMPLES = 64


@dataclass
class _Memory:
    status: GuardStatus = GuardStatus.CLEAR
    clearance_m: float = math.inf
    report: GuardReport | None = None
    stops: int = 0
    stop_ref_m: float | None = None  # clearance where the last stop happened, until left
    unknown_m: float = 0.0  # the accepted setpoint's distance to unknown space (live map)
    listeners: list[GuardEvent] = field(default_factory=list)


class CollisionGuard:
    """Callable as the servo step's ``guard``. Runs on the control thread."""

    def __init__(
        self,
        cfg: GuardConfig,
        capsules: CapsuleModel,
        world: WorldHolder,
        clock: Clock,
        wall_clock: Callable[[], float] | None = None,
    ) -> None:
        import time

        self.cfg = cfg
        self.capsules = capsules
        self.world = world
        self.clock = clock
        self._wall = wall_clock or time.time
        self._mem = _Memory()
        self._override = HeldSwitch(
            "override", "collision override", cfg.override_timeout_s, clock, self._emit
        )
        self._unmapped = HeldSwitch(
            "unmapped", "motion without a map", cfg.unmapped_timeout_s, clock, self._emit
        )
        self._line: UnmappedLine | None = None
        # the last check of the arm at rest, reused while the arm, the world and the params
        # are the same objects/values (a zero step's check depends on nothing else)
        self._rest: tuple[CollisionWorld, ServoParams, F64, PathCheck] | None = None
        self._mask = capsules.world_mask
        self._radius = capsules.radius_m
        # a path clear of the world by this much is clear for every decision below
        self._fast_clear_m = (
            cfg.base_margin_m
            + cfg.sweep_resolution_m / 2
            + cfg.restart_hysteresis_m
            + cfg.slow_down_m
            + 0.001
        )

    # ---- the operator's switches ---------------------------------------------------------
    def set_override(self, active: bool, by: str) -> None:
        self._override.set(active, by)

    def set_unmapped(self, active: bool, by: str) -> None:
        """The held acknowledgement of motion without a scanned map (logged, lapses)."""
        self._unmapped.set(active, by)

    def set_unmapped_line(self, q_from_rad: F64 | None, q_to_rad: F64 | None = None) -> None:
        """Allow (or, with None, stop allowing) the joint-space line q_from -> q_to with no
        map: the start-up path to a safe pose (planning/planner.py plans it)."""
        if q_from_rad is None or q_to_rad is None:
            self._line = None
            return
        tol = self.cfg.unmapped_line_tolerance_rad
        self._line = UnmappedLine(np.array(q_from_rad), np.array(q_to_rad), tol)

    def _override_active(self) -> bool:
        return self._override.active()

    # ---- events ---------------------------------------------------------------------------
    def add_listener(self, listener: GuardEvent) -> None:
        self._mem.listeners.append(listener)

    def _emit(self, kind: str, message: str, data: dict[str, object]) -> None:
        for listener in self._mem.listeners:
            listener(kind, message, data)

    def report(self) -> GuardReport | None:
        return self._mem.report

    def reset(self) -> None:
        """Forget the last decision (after the arm was placed elsewhere, e.g. re-homed)."""
        listeners = self._mem.listeners
        self._mem = _Memory(listeners=listeners)
        self._rest = None

    # ---- the check ------------------------------------------------------------------------
    def check_path(self, q_now: F64, nxt: ServoState, p: ServoParams) -> PathCheck:
        """Sample the step q_now -> q_next and the braking path q_next -> q_stop.

        Fast path: when one batched yes/no query shows every sample clear of the world by
        more than any decision here could need (``_fast_clear_m``), only q_next gets the exact
        query (for the report); the path minimum is then reported as q_next's value, which is
        safe because no decision distinguishes values above that bound.

        At rest (a zero step, zero velocity) the check depends only on q, the world and the
        params: it is computed once and reused until one of them changes, which makes an
        idle console cheap. ``_check_path`` is the uncached computation.
        """
        at_rest = not nxt.qd_rad_s.any() and np.array_equal(q_now, nxt.q_rad)
        if not at_rest:
            return self._check_path(q_now, nxt, p)
        world = self.world.current()
        rest = self._rest
        if (
            rest is not None
            and rest[0] is world
            and rest[1] is p
            and np.array_equal(rest[2], q_now)
        ):
            return rest[3]
        check = self._check_path(q_now, nxt, p)
        self._rest = (world, p, q_now.copy(), check)
        return check

    def _check_path(self, q_now: F64, nxt: ServoState, p: ServoParams) -> PathCheck:
        qd = nxt.qd_rad_s
        t_stop = float(np.max(np.abs(qd) / p.a_max_rad_s2))
        # the arm trails its setpoint by latency_s, then brakes: both lie along qd
        q_stop = nxt.q_rad + qd * (self.cfg.latency_s + t_stop / 2)
        ends = np.stack([q_now, nxt.q_rad, q_stop])
        p0, p1 = self.capsules.segments(ends)
        world = self.world.current()
        unknown_next = (
            math.inf
            if world.unknown is None
            else world.unknown.capsule_distance_m(p0[1], p1[1], self._radius, self._mask)
        )
        step_m = _max_travel(p0[0], p1[0], p0[1], p1[1])
        stop_m = _max_travel(p0[1], p1[1], p0[2], p1[2])
        res = self.cfg.sweep_resolution_m
        n_step = max(1, math.ceil(step_m / res))
        n_stop = math.ceil(stop_m / res)
        if n_step + n_stop > _MAX_SAMPLES:  # keep the cost bounded: coarser, so add the slack
            scale = _MAX_SAMPLES / (n_step + n_stop)
            n_step, n_stop = max(1, int(n_step * scale)), int(n_stop * scale)
        t1 = np.arange(1, n_step + 1)[:, None] / n_step
        qs = [q_now + (nxt.q_rad - q_now) * t1]
        if n_stop:
            t2 = np.arange(1, n_stop + 1)[:, None] / n_stop
            qs.append(nxt.q_rad + (q_stop - nxt.q_rad) * t2)
        samples = np.concatenate(qs)
        sp0, sp1 = self.capsules.segments(samples)
        best = _Best()
        at_next = math.inf
        shift = self.cfg.base_margin_m - self.cfg.self_margin_m
        far = bool(
            np.all(world.clear_batch(sp0, sp1, self._radius, self._fast_clear_m, self._mask))
        )
        exact = [n_step - 1] if far else range(len(samples))
        for i in exact:
            res_i = world.clearance(sp0[i], sp1[i], self._radius, self._mask)
            if res_i.clearance_m < best.c:
                pt = None if res_i.point_m is None else _tuple3(res_i.point_m)
                idx = res_i.capsule_index
                k = res_i.point_index
                best = _Best(
                    res_i.clearance_m,
                    self.capsules.names[idx] if idx >= 0 else None,
                    pt,
                    res_i.obstacle,
                    None,
                    float(world.inflation_m[k]) if k >= 0 else 0.0,
                )
            if i == n_step - 1:
                at_next = res_i.clearance_m
        world_min, world_next = best.c, at_next
        # self-collision keeps self_margin_m instead of base_margin_m: shift it onto one scale
        self_c, pair = self_clearance_batch(sp0, sp1, self._radius, self.capsules.self_pairs)
        k = int(np.argmin(self_c))
        if self_c[k] + shift < best.c:
            a, b = self.capsules.self_pairs[int(pair[k])]
            best = _Best(
                float(self_c[k]) + shift,
                self.capsules.names[a],
                None,
                "self",
                self.capsules.names[b],
            )
        self_next = float(self_c[n_step - 1])
        at_next = min(world_next, self_next + shift)
        v_link = step_m / p.dt_s
        return PathCheck(
            best.c,
            world_min,
            at_next,
            min(world_next, self_next),
            best.capsule,
            best.point,
            best.obstacle,
            best.other,
            v_link,
            stop_m,
            len(samples),
            best.u if best.obstacle == "point" else 0.0,
            unknown_next,
        )

    def required_m(self, override: bool) -> float:
        """The clearance every sample of the path must keep (speed enters through the path)."""
        base = self.cfg.override_min_clearance_m if override else self.cfg.base_margin_m
        return base + self.cfg.sweep_resolution_m / 2

    def __call__(
        self, state: ServoState, proposal: ServoState, qd_desired: F64, p: ServoParams
    ) -> ServoState:
        if not self.cfg.enabled:
            self._remember(GuardStatus.DISABLED, None, 0.0, 1.0, "guard disabled (simulation)")
            return proposal
        world = self.world.current()
        override = self._override_active()
        no_map = world.n_points == 0
        unmapped = self._unmapped.active()
        line = self._line
        on_line = (
            no_map
            and line is not None
            and line.contains(proposal.q_rad)
            and line.along(proposal.qd_rad_s)
        )
        if line is not None and line.reached(state.q_rad):
            self._line = None  # the safe pose is reached: the line is spent
        cap = 1.0
        if no_map:
            cap = self.cfg.no_map_speed_fraction
        elif world.unknown is not None:
            cap = self.unknown_cap(self._mem.unknown_m)
        if override:
            cap = min(cap, self.cfg.override_speed_fraction)
        if cap < 1.0:
            proposal = self._capped(state, proposal, qd_desired, cap, p)
        check = self.check_path(state.q_rad, proposal, p)
        if no_map and not (unmapped or on_line):
            return self._unmapped_only(state, proposal, check, override, p)
        if self._held_at_unknown(world, unmapped, state, proposal, check):
            return self._brake(state, check, self.required_m(override), p, at_unknown=True)
        c_now = self._mem.clearance_m
        stop_ref = self._mem.stop_ref_m
        # after a stop, closing in on the stop's clearance needs a little extra room (no
        # stop/go chatter); tangential moves (within closing_tolerance_m of it) need none
        closing = (
            stop_ref is not None and check.clearance_m < stop_ref - self.cfg.closing_tolerance_m
        )
        hyst = self.cfg.restart_hysteresis_m if closing else 0.0
        req = self.required_m(override) + hyst
        moving = bool(np.any(proposal.q_rad != state.q_rad))
        ok_status = GuardStatus.OVERRIDE if override else GuardStatus.CLEAR
        if not moving:
            held = (
                self._mem.status is GuardStatus.STOPPED
                and check.clearance_m < req + self.cfg.restart_hysteresis_m
            )
            status = GuardStatus.STOPPED if held or check.clearance_m < req else ok_status
            return self._accept(proposal, check, req, status, 1.0, "holding")
        if check.clearance_m >= req and check.world_m >= req + self.cfg.slow_down_m:
            return self._accept(proposal, check, req, ok_status, 1.0, "")
        if check.clearance_m > c_now + self.cfg.away_tolerance_m:  # never slow a retreat
            return self._accept(proposal, check, req, GuardStatus.MOVING_AWAY, 1.0, "moving away")
        if check.clearance_m >= req:
            x = min(1.0, (check.world_m - req) / self.cfg.slow_down_m)
            s = max(self.cfg.min_slow_scale, x)
            slowed, _ = propose(state, qd_desired * cap * s, p)
            slowed = ServoState(slowed.q_rad, slowed.qd_rad_s, proposal.status)
            check_s = self.check_path(state.q_rad, slowed, p)
            req_s = req
            if check_s.clearance_m >= req_s:
                status = GuardStatus.OVERRIDE if override else GuardStatus.SLOWING
                return self._accept(slowed, check_s, req_s, status, s, "near an obstacle")
        return self._brake(state, check, req, p)

    def unknown_cap(self, distance_m: float) -> float:
        """The speed cap near unknown space: 1 from ``unknown_caution_m`` on, falling
        linearly to ``no_map_speed_fraction`` at it (and inside it)."""
        f = self.cfg.no_map_speed_fraction
        x = min(max(distance_m / self.cfg.unknown_caution_m, 0.0), 1.0)
        return f + (1.0 - f) * x

    def _held_at_unknown(
        self,
        world: CollisionWorld,
        unmapped: bool,
        state: ServoState,
        proposal: ServoState,
        check: PathCheck,
    ) -> bool:
        """Policy "hold": at unknown space (distance <= 0) a step must leave it (gain
        distance to it) unless the operator holds the unmapped acknowledgement."""
        if self.cfg.unknown_policy != "hold" or world.unknown is None or unmapped:
            return False
        if self._mem.unknown_m > 0.0 or not bool(np.any(proposal.q_rad != state.q_rad)):
            return False
        return not check.unknown_next_m > self._mem.unknown_m + self.cfg.away_tolerance_m

    def _unmapped_only(
        self,
        state: ServoState,
        proposal: ServoState,
        check: PathCheck,
        override: bool,
        p: ServoParams,
    ) -> ServoState:
        """No map, no acknowledgement, not on a safe line: only a retreat from the known
        geometry, from inside its slow-down band, is accepted; anything else brakes."""
        req = self.required_m(override)
        c_now = self._mem.clearance_m
        moving = bool(np.any(proposal.q_rad != state.q_rad))
        retreat = (
            check.clearance_m > c_now + self.cfg.away_tolerance_m
            and c_now < req + self.cfg.slow_down_m
        )
        if moving and retreat:
            why = "no map: moving away from the known geometry"
            return self._accept(proposal, check, req, GuardStatus.NO_MAP, 1.0, why)
        braked, _ = propose(state, np.zeros_like(state.qd_rad_s), p)
        result = ServoState(braked.q_rad, braked.qd_rad_s, state.status)
        after = self.check_path(state.q_rad, result, p) if moving else check
        why = "no map: hold the unmapped acknowledgement, or go to a safe pose" if moving else ""
        self._accept(result, after, req, GuardStatus.NO_MAP, 0.0, why or "holding (no map)")
        return result

    # ---- outcomes -------------------------------------------------------------------------
    def _capped(
        self, state: ServoState, proposal: ServoState, qd_desired: F64, cap: float, p: ServoParams
    ) -> ServoState:
        ratio = float(np.max(np.abs(qd_desired) / p.v_max_rad_s))
        if ratio <= cap:
            return proposal
        capped, _ = propose(state, qd_desired * (cap / ratio), p)
        return ServoState(capped.q_rad, capped.qd_rad_s, proposal.status)

    def _brake(
        self,
        state: ServoState,
        check: PathCheck,
        req: float,
        p: ServoParams,
        *,
        at_unknown: bool = False,
    ) -> ServoState:
        braked, _ = propose(state, np.zeros_like(state.qd_rad_s), p)
        # the braking step follows the path verified on the previous tick; report where it is
        after = self.check_path(state.q_rad, braked, p)
        reason = (
            "at unknown space: hold the unmapped acknowledgement, or move away from it"
            if at_unknown
            else _reason(check, req)
        )
        if self._mem.stop_ref_m is None:  # a new stop, not the same one held on
            self._mem.stop_ref_m = self._mem.clearance_m
            self._mem.stops += 1
            self._emit(
                "guard_stop",
                reason,
                {
                    "clearance_m": check.clearance_m,
                    "required_m": req,
                    "capsule": check.capsule,
                    "obstacle": check.obstacle,
                    "point_m": check.point_m,
                    "other_capsule": check.other_capsule,
                },
            )
        result = ServoState(braked.q_rad, braked.qd_rad_s, state.status)
        self._accept(result, after, req, GuardStatus.STOPPED, 0.0, reason)
        return result

    def _accept(
        self,
        nxt: ServoState,
        check: PathCheck,
        req: float,
        status: GuardStatus,
        scale: float,
        reason: str,
    ) -> ServoState:
        self._mem.clearance_m = check.at_next_m
        self._mem.unknown_m = check.unknown_next_m
        ref = self._mem.stop_ref_m
        if ref is not None and check.at_next_m > ref + self.cfg.restart_hysteresis_m:
            self._mem.stop_ref_m = None  # the arm has really left the stop: re-armed
        self._remember(status, check, req, scale, reason)
        return nxt

    def _remember(
        self, status: GuardStatus, check: PathCheck | None, req: float, scale: float, reason: str
    ) -> None:
        world = self.world.current()
        ov, um = self._override.snapshot(), self._unmapped.snapshot()
        horizon = world.horizon_m
        at = check.true_at_next_m if check else math.inf
        no_map = world.n_points == 0
        if no_map and status not in (GuardStatus.STOPPED, GuardStatus.DISABLED):
            status = GuardStatus.NO_MAP  # never "clear" without a map
        self._mem.status = status
        self._mem.report = GuardReport(
            status=status,
            clearance_m=at if at < horizon else None,
            margin_m=req + (check.stopping_distance_m if check else 0.0),
            required_m=req,
            stopping_distance_m=check.stopping_distance_m if check else 0.0,
            slow_down_m=self.cfg.slow_down_m,
            speed_scale=scale,
            closest_capsule=check.capsule if check else None,
            closest_point_m=check.point_m if check else None,
            obstacle=check.obstacle if check else "none",
            other_capsule=check.other_capsule if check else None,
            override=ov.active,
            override_expires_in_s=self._override.expires_in_s(),
            override_by=ov.by,
            no_map=no_map,
            map_points=world.n_points,
            map_id=world.map_id,
            map_age_s=self._wall() - world.built_at if world.n_points else None,
            stops=self._mem.stops,
            reason=reason,
            uncertainty_m=check.uncertainty_m if check else 0.0,
            unmapped=um.active,
            unmapped_expires_in_s=self._unmapped.expires_in_s(),
            unmapped_by=um.by,
            unmapped_line=self._line is not None,
            scene_primitives=world.scene.n_primitives,
            unknown_distance_m=None
            if world.unknown is None or not math.isfinite(self._mem.unknown_m)
            else self._mem.unknown_m,
            unknown_speed_cap=self.unknown_cap(self._mem.unknown_m)
            if world.unknown is not None and not no_map
            else 1.0,
        )


@dataclass
class _Best:
    c: float = math.inf
    capsule: str | None = None
    point: tuple[float, float, float] | None = None
    obstacle: str = "none"
    other: str | None = None
    u: float = 0.0


def _max_travel(a0: F64, a1: F64, b0: F64, b1: F64) -> float:
    """The farthest any capsule end moves between two placements (C, 3) each."""
    return float(
        max(np.max(np.linalg.norm(b0 - a0, axis=1)), np.max(np.linalg.norm(b1 - a1, axis=1)))
    )


def _tuple3(v: F64) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def _reason(check: PathCheck, req: float) -> str:
    what = {
        "floor": "the floor",
        "point": "a map point",
        "scene": "the known geometry",
        "self": f"{check.other_capsule}",
    }.get(check.obstacle, "an obstacle")
    return (
        f"{check.capsule} would come within {check.clearance_m * 1000:.0f} mm of {what} "
        f"(needs {req * 1000:.0f} mm at {check.v_link_m_s:.2f} m/s)"
    )


def empty_world_for(cfg: GuardConfig) -> CollisionWorld:
    return CollisionWorld.empty(floor_z_m=cfg.floor_z_m, horizon_m=cfg.horizon_m)
