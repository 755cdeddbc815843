"""The collision world: a scanned cloud (and an optional floor) turned into a query structure.

:class:`CollisionWorld` is immutable: a new scan builds a new world, and
:class:`WorldHolder` swaps it in atomically when its build is done, so the control loop never
waits for a build and never sees half of one. :func:`warmup` compiles the numba kernels
(cached on disk, ``cache=True``) so the first control tick does not pay for it.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from rigconsole.collision.clearance import Bools, ClearanceResult, VoxelGrid, clearance_brute
from rigconsole.collision.gaps import sampling_gap_m
from rigconsole.collision.grid_build import build_grid
from rigconsole.collision.scene import StaticScene, combine_results
from rigconsole.collision.unknown import UnknownField

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
log = logging.getLogger(__name__)
__all__ = [
    "DEFAULT_HORIZON_M",
    "CollisionWorld",
    "UnknownSpace",
    "WorldHolder",
    "WorldSettings",
    "build_grid",
    "warmup",
]

DEFAULT_HORIZON_M = 0.10


# ---- the world -------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class CollisionWorld:
    """An immutable snapshot of the obstacles: a cloud in the base frame (each point with its
    inflation, the map's local uncertainty), an optional floor and the static scene (the known
    geometry from config: exact primitives, there with or without a map).

    Build with :meth:`build`. ``horizon_m`` is the default horizon of :meth:`clearance`;
    ``built_at`` is wall time (``time.time``), ``build_s`` the build's duration.
    """

    grid: VoxelGrid
    floor_z_m: float | None
    horizon_m: float
    build_s: float
    built_at: float
    map_id: str
    version: int
    scene: StaticScene = StaticScene.EMPTY
    # the live map's unknown space (collision/unknown.py); None: a map of points only
    unknown: UnknownField | None = None

    @classmethod
    def build(
        cls,
        points_base_m: F64,
        *,
        floor_z_m: float | None = None,
        horizon_m: float = DEFAULT_HORIZON_M,
        cell_m: float | None = None,
        map_id: str = "",
        version: int = 0,
        wall_clock: Callable[[], float] = time.time,
        inflation_m: F64 | None = None,
        scene: StaticScene | None = None,
    ) -> CollisionWorld:
        """points_base_m (N, 3), N may be 0; ``inflation_m`` (N,) the points' inflations.
        ``cell_m`` defaults to the horizon (2.5..25 cm)."""
        if not horizon_m > 0:
            raise ValueError("horizon_m must be positive")
        cell = cell_m if cell_m is not None else min(max(horizon_m, 0.025), 0.25)
        t0 = time.perf_counter()
        grid = build_grid(points_base_m, cell_m=cell, inflation_m=inflation_m)
        build_s = time.perf_counter() - t0
        return cls(
            grid,
            floor_z_m,
            float(horizon_m),
            build_s,
            wall_clock(),
            map_id,
            version,
            scene or StaticScene.EMPTY,
        )

    @classmethod
    def empty(
        cls,
        *,
        floor_z_m: float | None = None,
        horizon_m: float = DEFAULT_HORIZON_M,
        scene: StaticScene | None = None,
    ) -> CollisionWorld:
        """A world without points (the floor and the scene only): no map point is reported."""
        return cls.build(np.zeros((0, 3)), floor_z_m=floor_z_m, horizon_m=horizon_m, scene=scene)

    @property
    def n_points(self) -> int:
        return self.grid.n_points

    @property
    def points_m(self) -> F64:
        """(N, 3) the cloud, in cell order."""
        return self.grid.points_m

    @property
    def inflation_m(self) -> F64:
        """(N,) each point's inflation (its local uncertainty), in cell order."""
        return self.grid.inflation_m

    def clearance(
        self,
        p0_m: F64,
        p1_m: F64,
        radius_m: F64,
        mask: Bools | None = None,
        *,
        horizon_m: float | None = None,
    ) -> ClearanceResult:
        """Clearance of capsules (C, 3), (C, 3), (C,) to the points and the floor.

        ``mask`` (C,) picks the capsules that take part (``CapsuleModel.world_mask``; all if
        None). ``horizon_m``: None = the world's, ``math.inf`` = exact unbounded.
        """
        horizon = self.horizon_m if horizon_m is None else horizon_m
        res = self.grid.clearance(
            p0_m, p1_m, radius_m, horizon_m=horizon, mask=mask, floor_z_m=self.floor_z_m
        )
        if self.scene.n_primitives == 0:
            return res
        return combine_results(res, self.scene.clearance(p0_m, p1_m, radius_m, mask), horizon)

    def clear_batch(
        self, p0_m: F64, p1_m: F64, radius_m: F64, margin_m: float, mask: Bools | None = None
    ) -> Bools:
        """(B, C, 3) segments -> (B,) True where every capsule's clearance exceeds margin_m."""
        ok = self.grid.clear_batch(
            p0_m, p1_m, radius_m, margin_m, mask=mask, floor_z_m=self.floor_z_m
        )
        if self.scene.n_primitives:
            ok &= self.scene.clear_batch(p0_m, p1_m, radius_m, margin_m, mask)
        return ok

    def clearance_brute(
        self,
        p0_m: F64,
        p1_m: F64,
        radius_m: F64,
        mask: Bools | None = None,
        *,
        horizon_m: float = math.inf,
    ) -> ClearanceResult:
        """The reference: every point against every segment (slow; tests and benchmarks). The
        scene's exact primitives join through their own kernel, which the tests hold equal
        to the simulator's analytic world (tests/unit/test_collision_scene.py)."""
        res = clearance_brute(
            self.grid.points_m,
            p0_m,
            p1_m,
            radius_m,
            mask=mask,
            floor_z_m=self.floor_z_m,
            horizon_m=horizon_m,
            inflation_m=self.grid.inflation_m,
        )
        if self.scene.n_primitives == 0:
            return res
        ref = self.scene.clearance(p0_m, p1_m, radius_m, mask)
        return combine_results(res, ref, horizon_m)


def warmup() -> float:
    """Compile (or load from the on-disk cache) every kernel; returns the seconds it took."""
    t0 = time.perf_counter()
    rng = np.random.default_rng(0)
    world = CollisionWorld.build(rng.uniform(-1, 1, (200, 3)), floor_z_m=-1.0)
    p0, p1, radius = rng.uniform(-1, 1, (2, 3)), rng.uniform(-1, 1, (2, 3)), np.full(2, 0.05)
    world.clearance(p0, p1, radius)
    world.clearance(p0, p1, radius, horizon_m=math.inf)
    world.clear_batch(p0[None], p1[None], radius, 0.01)
    StaticScene.warmup()
    sampling_gap_m(rng.uniform(-1, 1, (20, 3)), 0.5)
    UnknownField.warmup()
    return time.perf_counter() - t0


# ---- holding the current world ---------------------------------------------------------------
@dataclass(frozen=True)
class WorldSettings:
    """How :class:`WorldHolder` builds its worlds (see :meth:`CollisionWorld.build`)."""

    floor_z_m: float | None = None
    horizon_m: float = DEFAULT_HORIZON_M
    cell_m: float | None = None
    scene: StaticScene = StaticScene.EMPTY  # the known geometry, in every world built


Builder = Callable[[F64, WorldSettings, str, int], CollisionWorld]


def _default_builder(
    points_m: F64, settings: WorldSettings, map_id: str, version: int
) -> CollisionWorld:
    """points_m (N, 3), or (N, 4) with each point's inflation as the fourth column."""
    pts = np.asarray(points_m, dtype=np.float64)
    infl = pts[:, 3] if pts.ndim == 2 and pts.shape[1] == 4 else None
    return CollisionWorld.build(
        pts[:, :3] if infl is not None else pts,
        inflation_m=infl,
        floor_z_m=settings.floor_z_m,
        horizon_m=settings.horizon_m,
        cell_m=settings.cell_m,
        map_id=map_id,
        version=version,
        scene=settings.scene,
    )


class WorldHolder:
    """Holds the current :class:`CollisionWorld`; rebuilds on a thread and swaps atomically.

    Readers call :meth:`current` (one attribute read, no lock) and keep using the world they
    got. A rebuild swaps in its world when it is done, unless a newer rebuild got there first.
    ``builder`` is injectable so tests can hold a build in progress.
    """

    def __init__(
        self,
        settings: WorldSettings | None = None,
        *,
        world: CollisionWorld | None = None,
        builder: Builder = _default_builder,
    ) -> None:
        self.settings = settings or WorldSettings()
        self._builder = builder
        empty = np.zeros((0, 3))
        if world is None:  # start empty (not through ``builder``, which may be a test's gate)
            world = _default_builder(empty, self.settings, "", 0)
        self._current = world
        self._lock = threading.Lock()  # writers only: version numbers and the swap
        self._next_version = self._current.version + 1

    def current(self) -> CollisionWorld:
        """The newest finished world (never blocks)."""
        return self._current

    def rebuild(
        self,
        points_base_m: F64,
        *,
        map_id: str = "",
        settings: WorldSettings | None = None,
        inflation_m: F64 | None = None,
        unknown: UnknownSpace | None = None,
    ) -> CollisionWorld:
        """Build now, on the caller's thread, and swap in the result. ``inflation_m`` (N,):
        each point's local uncertainty (control/guard.py), zeros if None; ``unknown``: the
        live map's unknown voxels (their distance field is built here too)."""
        version = self._take_version()
        pts = _with_inflation(points_base_m, inflation_m)
        world = _with_unknown(
            self._builder(pts, settings or self.settings, map_id, version), unknown
        )
        self._swap(world)
        return world

    def rebuild_async(
        self,
        points_base_m: F64,
        *,
        map_id: str = "",
        settings: WorldSettings | None = None,
        inflation_m: F64 | None = None,
        unknown: UnknownSpace | None = None,
    ) -> Future[CollisionWorld]:
        """Build on a background thread; the future resolves to the new world once swapped in."""
        version = self._take_version()
        points = _with_inflation(points_base_m, inflation_m)  # a copy: the caller may reuse it
        future: Future[CollisionWorld] = Future()
        use = settings or self.settings

        def run() -> None:
            try:
                world = _with_unknown(self._builder(points, use, map_id, version), unknown)
            except Exception as exc:
                log.exception("collision world build %d failed", version)
                future.set_exception(exc)
                return
            self._swap(world)
            future.set_result(world)

        threading.Thread(target=run, name=f"collision-world-{version}", daemon=True).start()
        return future

    def warmup(self) -> float:
        """Compile the kernels now (see :func:`warmup`), before the first control tick."""
        return warmup()

    def _take_version(self) -> int:
        with self._lock:
            version = self._next_version
            self._next_version += 1
            return version

    def _swap(self, world: CollisionWorld) -> None:
        with self._lock:
            if world.version > self._current.version:
                self._current = world


def _with_inflation(points_m: F64, inflation_m: F64 | None) -> F64:
    """A copy of points (N, 3), with the inflations as a fourth column when given."""
    pts = np.array(points_m, dtype=np.float64).reshape(-1, 3)
    if inflation_m is None:
        return pts
    infl = np.asarray(inflation_m, dtype=np.float64).reshape(-1)
    if infl.shape != (len(pts),):
        raise ValueError("inflation_m must have one value per point")
    return np.column_stack([pts, infl])


@dataclass(frozen=True)
class UnknownSpace:
    """The live map's unknown voxels as sent between processes: ``packed`` is
    ``np.packbits`` of the (nx, ny, nz) mask (C order)."""

    packed: NDArray[np.uint8]
    dims: tuple[int, int, int]
    lo_m: tuple[float, float, float]
    voxel_m: float

    @classmethod
    def of(
        cls, mask: NDArray[np.bool_], lo_m: tuple[float, float, float], voxel_m: float
    ) -> UnknownSpace:
        m = np.asarray(mask, dtype=bool)
        return cls(np.packbits(m.ravel()), (m.shape[0], m.shape[1], m.shape[2]), lo_m, voxel_m)

    def mask(self) -> NDArray[np.bool_]:
        n = self.dims[0] * self.dims[1] * self.dims[2]
        out: NDArray[np.bool_] = np.unpackbits(self.packed, count=n).astype(bool).reshape(self.dims)
        return out

    def field(self) -> UnknownField:
        return UnknownField.from_mask(self.mask(), self.lo_m, self.voxel_m)


def _with_unknown(world: CollisionWorld, unknown: UnknownSpace | None) -> CollisionWorld:
    return world if unknown is None else replace(world, unknown=unknown.field())
