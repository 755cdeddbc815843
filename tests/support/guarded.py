"""A guarded servo loop on the simulated arm with a manual clock, and point-cloud makers."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rigconsole.clock import ManualClock
from rigconsole.collision import CapsuleModel, CollisionWorld, WorldHolder, WorldSettings
from rigconsole.collision.scene import StaticScene
from rigconsole.config import ConsoleConfig, GuardConfig, load_config
from rigconsole.control.commands import Mode
from rigconsole.control.guard import CollisionGuard
from rigconsole.control.loop import ServoLoop
from rigconsole.kinematics import ArmKinematics
from rigconsole.mapping.uncertainty import map_inflation_m
from rigconsole.sim.arm import SimArm

CFG = load_config()


@dataclass
class Guarded:
    cfg: ConsoleConfig
    clock: ManualClock
    arm: SimArm
    loop: ServoLoop
    guard: CollisionGuard
    holder: WorldHolder
    capsules: CapsuleModel
    kin: ArmKinematics
    events: list[tuple[str, str, dict[str, object]]]

    @property
    def dt(self) -> float:
        return self.loop.params.dt_s

    def tick(self, n: int = 1) -> None:
        for _ in range(n):
            self.clock.advance(self.dt)
            self.loop.tick()

    def jog(self, mode: Mode, v: tuple[float, ...], ticks: int) -> None:
        """Hold a streamed command (as the gamepad does) for ``ticks`` ticks."""
        for _ in range(ticks):
            self.loop.command_velocity(mode, tuple(v), source="teleop")  # type: ignore[arg-type]
            self.tick()

    def true_clearance_m(self) -> float:
        """Exact (brute-force) clearance of the measured arm to the map and itself."""
        q = self.arm.read_joints()
        p0, p1 = self.capsules.segments(q)
        world = self.holder.current()
        c = world.clearance_brute(p0, p1, self.capsules.radius_m, self.capsules.world_mask)
        s, _ = self.capsules.self_clearance(p0, p1)
        return min(c.clearance_m, float(s))


def make_guarded(
    points_m: np.ndarray | None,
    *,
    q0: np.ndarray | None = None,
    guard_cfg: GuardConfig | None = None,
    speed_level: int = 4,
    inflation_m: np.ndarray | None = None,
    scene: StaticScene | None = None,
) -> Guarded:
    """A guarded loop at q0 (the scan pose). The map's points get their uncertainty as the
    product computes it (mapping/uncertainty.py: the sampling gap) unless ``inflation_m``
    says otherwise."""
    cfg = CFG
    gcfg = guard_cfg or cfg.guard
    clock = ManualClock()
    kin = ArmKinematics(cfg.arm)
    start = np.array(cfg.arm.named_poses["scan"]) if q0 is None else q0
    arm = SimArm(cfg.arm, clock)
    arm.initialize()  # instant on a manual clock
    arm.home()
    arm.place(start)
    capsules = CapsuleModel(cfg.arm, kin)
    pts = np.zeros((0, 3)) if points_m is None else points_m
    infl = map_inflation_m(pts, gcfg) if inflation_m is None else inflation_m
    settings = WorldSettings(floor_z_m=gcfg.floor_z_m, horizon_m=gcfg.horizon_m,
                             scene=scene or StaticScene.EMPTY)  # fmt: skip
    holder = WorldHolder(  # a rebuilt map keeps the floor and the scene, as in the product
        settings,
        world=CollisionWorld.build(
            pts, floor_z_m=gcfg.floor_z_m, horizon_m=gcfg.horizon_m, inflation_m=infl, scene=scene
        ),
    )
    guard = CollisionGuard(gcfg, capsules, holder, clock)
    events: list[tuple[str, str, dict[str, object]]] = []
    guard.add_listener(lambda k, m, d: events.append((k, m, d)))
    loop = ServoLoop(cfg.arm, cfg.servo, arm, kin, clock, guard=guard)
    loop.set_speed_level(speed_level)
    loop.request_resync()
    return Guarded(cfg, clock, arm, loop, guard, holder, capsules, kin, events)


def wall_points(x_m: float, *, y=(-0.5, 0.5), z=(0.0, 0.9), step_m: float = 0.01) -> np.ndarray:
    """A vertical wall of points at x = x_m."""
    ys = np.arange(y[0], y[1] + 1e-9, step_m)
    zs = np.arange(z[0], z[1] + 1e-9, step_m)
    Y, Z = np.meshgrid(ys, zs)
    return np.column_stack([np.full(Y.size, x_m), Y.ravel(), Z.ravel()])


def tcp_x_offset_to(points: np.ndarray, g: Guarded) -> float:
    return float(np.min(points[:, 0]) - g.kin.tcp_m(g.arm.read_joints())[0])


__all__ = ["CFG", "Guarded", "make_guarded", "math", "tcp_x_offset_to", "wall_points"]
