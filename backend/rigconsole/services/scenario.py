"""Scenarios for testers (simulation only): the true world's obstacles, device faults, the time
scale and a power-on reset, as ``/api/sim/`` offers them (api/routes/sim.py).

The true world lives twice, like the map: in the control core, where the simulated range
sensors see it (core/sim_requests.py), and here, where the simulated cameras and the 3D view's
truth layer render it. This service holds the list, sends it to the core first (the core
validates it), then swaps the web copy. The guard's collision world is not touched: an added
or moved obstacle is known to the guard only once a scan has seen it, as on the real rig.
A restarted core gets the world and the time scale again. Every call is an event.
"""

from __future__ import annotations

import threading
from typing import TYPE_CHECKING, Any

from rigconsole.config import Primitive, WorldConfig
from rigconsole.errors import BadRequest, Conflict, Refused

if TYPE_CHECKING:
    from rigconsole.rig import RigService

MAX_OBSTACLES = 64
DEVICES = ("ptu", "range", "camera", "arm")


class UnknownObstacle(LookupError):
    """No obstacle of that name: HTTP 404."""


class ScenarioService:
    def __init__(self, rig: RigService) -> None:
        self.rig = rig
        self._lock = threading.Lock()
        self._start = list(rig.cfg.sim.world.primitives)
        self._world: list[Primitive] = list(self._start)
        rig.core.on_restart.append(self._resync)

    # ---- the true world ------------------------------------------------------------------
    def obstacles(self) -> list[Primitive]:
        with self._lock:
            return list(self._world)

    def add(self, prim: Primitive, role: str) -> Primitive:
        with self._lock:
            if any(p.name == prim.name for p in self._world):
                raise Refused("obstacle_exists", f"an obstacle named {prim.name!r} exists")
            if len(self._world) >= MAX_OBSTACLES:
                raise Refused("too_many_obstacles", f"at most {MAX_OBSTACLES} obstacles")
            self._apply([*self._world, prim])
        self._log("sim_obstacle_added", f"obstacle {prim.name} ({prim.kind}) added", role, prim)
        return prim

    def move(
        self,
        name: str,
        role: str,
        *,
        by_m: tuple[float, float, float] | None = None,
        to_m: tuple[float, float, float] | None = None,
        yaw_rad: float | None = None,
    ) -> Primitive:
        with self._lock:
            i = self._index(name)
            old = self._world[i]
            centre = to_m or old.centre_m
            if by_m is not None:
                centre = (centre[0] + by_m[0], centre[1] + by_m[1], centre[2] + by_m[2])
            update: dict[str, Any] = {"centre_m": centre}
            if yaw_rad is not None:
                update["yaw_rad"] = yaw_rad
            new = old.model_copy(update=update)
            self._apply([*self._world[:i], new, *self._world[i + 1 :]])
        self._log("sim_obstacle_moved", f"obstacle {name} moved to {_fmt(new.centre_m)} m",
                  role, new)  # fmt: skip
        return new

    def remove(self, name: str, role: str) -> None:
        with self._lock:
            i = self._index(name)
            gone = self._world[i]
            self._apply([*self._world[:i], *self._world[i + 1 :]])
        self._log("sim_obstacle_removed", f"obstacle {name} removed", role, gone)

    def _index(self, name: str) -> int:
        for i, p in enumerate(self._world):
            if p.name == name:
                return i
        raise UnknownObstacle(f"no obstacle named {name!r}")

    def _apply(self, world: list[Primitive]) -> None:
        """Core first (it validates and may refuse), then the web copy. Caller holds the lock."""
        cfg = WorldConfig(primitives=world)
        self.rig.core.call("sim", action="set_world", primitives=_dump(world), sync_state=True)
        if self.rig.sim_world is not None:
            self.rig.sim_world.replace(cfg)
        self._world = world

    # ---- faults --------------------------------------------------------------------------
    def faults(self) -> dict[str, Any]:
        got: dict[str, Any] = self.rig.core.call("sim", action="faults")
        got["camera_lost"] = self.rig.camera_faults.lost
        return got

    def inject(self, device: str, fault: str, role: str, **detail: Any) -> dict[str, Any]:
        self._fault(device, fault, **detail)
        data = {"device": device, "fault": fault, **detail}
        self.rig.events.record("sim_fault", f"{device} fault injected: {fault}", role=role,
                               data=data)  # fmt: skip
        return self.faults()

    def clear(self, device: str, role: str) -> dict[str, Any]:
        self._fault(device, None)
        self.rig.events.record("sim_fault_cleared", f"{device} faults cleared", role=role,
                               data={"device": device})  # fmt: skip
        return self.faults()

    def _fault(self, device: str, fault: str | None, **detail: Any) -> None:
        call = self.rig.core.call
        if device == "ptu":
            call("sim", action="ptu_fault", fault=fault, sync_state=True)
        elif device == "range":
            call("sim", action="range_fault", fault=fault, sensor=detail.get("sensor"),
                 value_v=detail.get("value_v"), sync_state=True)  # fmt: skip
        elif device == "arm":
            reason = None if fault is None else (detail.get("reason") or "injected")
            call("sim", action="arm_fault", reason=reason, sync_state=True)
        elif device == "camera":
            self.rig.camera_faults.lost = fault is not None
        else:
            raise BadRequest(f"device is one of {', '.join(DEVICES)}", field="device")

    # ---- time and power ------------------------------------------------------------------
    def set_time_scale(self, time_scale: float, role: str) -> float:
        clock = self.rig.sim_clock
        if clock is None:
            raise Conflict("the rig is not simulated")
        old = clock.time_scale
        self.rig.core.call("sim", action="time_scale", time_scale=time_scale)
        clock.set_scale(time_scale)
        self.rig.events.record("sim_time_scale", f"time scale {old:g} -> {time_scale:g}",
                               role=role, data={"from": old, "to": time_scale})  # fmt: skip
        return time_scale

    def reset(self, role: str, *, keep_obstacles: bool) -> dict[str, Any]:
        """The rig as at power-on (core/sim_requests.py), the cameras back, and unless
        ``keep_obstacles`` the configured world. The PTU and the sensors' bridge show a fault
        (``power cycled``) until their drivers have reconnected, as after a real power cycle:
        a script waits for the state's ``ptu.fault`` and ``sensors.fault`` to be null."""
        running = self.rig.scanner.active
        if running is not None:
            self.rig.scanner.cancel(running)
        self.rig.core.call("sim", action="power_on", sync_state=True)
        self.rig.camera_faults.lost = False
        if not keep_obstacles:
            with self._lock:
                self._apply(list(self._start))
        self.rig.events.record("sim_reset", "simulated rig reset to power-on", role=role,
                               data={"keep_obstacles": keep_obstacles})  # fmt: skip
        return self.faults()

    def _resync(self) -> None:
        """A new core starts from the configured world and time scale: give it ours."""
        with self._lock:
            world = list(self._world)
        self.rig.core.call("sim", action="set_world", primitives=_dump(world))
        if self.rig.sim_clock is not None:
            self.rig.core.call("sim", action="time_scale",
                               time_scale=self.rig.sim_clock.time_scale)  # fmt: skip

    def _log(self, kind: str, message: str, role: str, prim: Primitive) -> None:
        self.rig.events.record(kind, message, role=role, data=prim.model_dump(mode="json"))


def _dump(world: list[Primitive]) -> list[dict[str, Any]]:
    return [p.model_dump(mode="json") for p in world]


def _fmt(v: tuple[float, float, float]) -> str:
    return "(" + ", ".join(f"{x:.3f}" for x in v) + ")"
