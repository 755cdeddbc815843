"""Planning scenes for the benchmark and the tests: analytic worlds (sim/world.py) sampled into
maps, and goal regions that make the queries interesting.

- ``wall_pipe``: the default simulated world (config/sim.toml): a wall in front, a pipe beside;
- ``wall_gap``: a wall close in front with a window the arm must reach through;
- ``shelf``: an open shelf whose middle slot holds the goal, between two boards.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rigconsole.config import Primitive, WorldConfig, load_config
from rigconsole.sim.world import SimWorld

F64 = NDArray[np.float64]
SCENES = ("wall_pipe", "wall_gap", "shelf")
BOUNDS_M = ((-0.8, -0.8, 0.0), (0.9, 0.8, 1.0))


@dataclass(frozen=True)
class GoalRegion:
    """TCP goals: a box of positions, pitch and roll ranges (radians)."""

    lo_m: tuple[float, float, float]
    hi_m: tuple[float, float, float]
    pitch_rad: tuple[float, float]
    roll_rad: tuple[float, float]


def _box(
    name: str, centre: tuple[float, float, float], half: tuple[float, float, float]
) -> Primitive:
    return Primitive(kind="box", name=name, centre_m=centre, half_extents_m=half)


def scene_world(scene: str) -> WorldConfig:
    if scene == "wall_pipe":
        cfg = load_config().sim.world
        return WorldConfig(primitives=[p for p in cfg.primitives if p.kind != "plane"])
    if scene == "wall_gap":
        # wall plane and half thickness; the window is y -0.17..0.17, z 0.15..0.62 (the PTU
        # head rides above the forearm and must pass too)
        x, t = 0.42, 0.01
        return WorldConfig(primitives=[
            _box("left", (x, -0.385, 0.45), (t, 0.215, 0.45)),
            _box("right", (x, 0.385, 0.45), (t, 0.215, 0.45)),
            _box("below", (x, 0.0, 0.075), (t, 0.17, 0.075)),
            _box("above", (x, 0.0, 0.76), (t, 0.17, 0.14)),
        ])  # fmt: skip
    if scene == "shelf":
        x0, x1, hw = 0.40, 0.60, 0.25  # front, back, half width
        cx, hx = 0.5 * (x0 + x1), 0.5 * (x1 - x0)
        boards = [0.02, 0.12, 0.56, 0.80]  # board centres; the goal slot is 0.13..0.55
        prims = [_box(f"board{i}", (cx, 0.0, z), (hx, hw, 0.01)) for i, z in enumerate(boards)]
        prims += [
            _box("side_l", (cx, -hw - 0.01, 0.41), (hx, 0.01, 0.41)),
            _box("side_r", (cx, hw + 0.01, 0.41), (hx, 0.01, 0.41)),
            _box("back", (x1 + 0.01, 0.0, 0.41), (0.01, hw + 0.02, 0.41)),
        ]
        return WorldConfig(primitives=prims)
    raise ValueError(f"unknown scene {scene!r}; known: {', '.join(SCENES)}")


def goal_region(scene: str) -> GoalRegion | None:
    """Where the interesting goals are (through the gap, into the shelf); None: anywhere."""
    if scene == "wall_gap":
        return GoalRegion((0.54, -0.05, 0.28), (0.58, 0.05, 0.35), (-0.3, 0.3), (-0.5, 0.5))
    if scene == "shelf":
        return GoalRegion((0.47, -0.10, 0.22), (0.52, 0.10, 0.30), (-0.4, -0.1), (-0.5, 0.5))
    return None


def scene_points(scene: str, spacing_m: float, rng: np.random.Generator) -> F64:
    """The scene's surfaces sampled ``spacing_m`` apart (the floor is the guard's plane)."""
    world = SimWorld(scene_world(scene))
    pts = world.sample_surface_points(spacing_m, *BOUNDS_M, rng)
    out: F64 = pts[pts[:, 2] > 0.005]
    return out
