"""The workspace's occupancy: free / occupied / unknown per voxel, carved by every ray.

A voxel grid over the box ``[mapping] lo_m .. hi_m`` (``voxel_m`` cells). Each voxel keeps a
log-odds of being occupied, OctoMap's update (hit +0.85, miss -0.41, clamped to -2..3.5) applied
once per scan with that scan's counts (mapping/ray_kernels.py: a voxel is missed when its centre
lies in a ray's beam and its whole extent nearer than the reading minus the slack, hit when an
echo ends in it), and whether anything was ever observed there. Unknown = never observed.
The arm's own body at each scan pose is free (it stood there).

Why not the ``octomap-python`` binding: it installs (a wheel), but its rays are infinitely
thin (``insertPointCloud`` frees every voxel a line crosses): a ray passing a millimetre beside
a surface carves it, which is exactly what the GP2D12's 2 x 0.02 rad beam must not do.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rigconsole.mapping.ray_kernels import carve_counts
from rigconsole.mapping.rays import Rays
from rigconsole.mapping_config import MappingConfig

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
Bools = NDArray[np.bool_]

L_HIT = 0.85  # log-odds of p = 0.7
L_MISS = -0.405  # log-odds of p = 0.4
L_MIN, L_MAX = -2.0, 3.5
FREE, OCCUPIED, UNKNOWN = 0, 1, 2


@dataclass(frozen=True)
class GridSpec:
    lo_m: tuple[float, float, float]
    voxel_m: float
    dims: tuple[int, int, int]

    @classmethod
    def from_config(cls, cfg: MappingConfig) -> GridSpec:
        dims = tuple(
            max(1, math.ceil((h - lo) / cfg.voxel_m - 1e-9))
            for lo, h in zip(cfg.lo_m, cfg.hi_m, strict=True)
        )
        return cls(cfg.lo_m, cfg.voxel_m, (dims[0], dims[1], dims[2]))

    @property
    def n_voxels(self) -> int:
        return self.dims[0] * self.dims[1] * self.dims[2]

    def centres_m(self, flat_index: I64) -> F64:
        """(K,) flat voxel indices -> (K, 3) voxel centres."""
        nx, ny = self.dims[0], self.dims[1]
        i = np.asarray(flat_index, np.int64)
        idx = np.stack([i % nx, (i // nx) % ny, i // (nx * ny)], axis=1)
        out: F64 = np.asarray(self.lo_m) + (idx + 0.5) * self.voxel_m
        return out

    def flat_index(self, points_m: F64) -> tuple[I64, Bools]:
        """(K, 3) -> the flat index of each point's voxel (0 outside) and whether inside."""
        cells = np.floor((np.asarray(points_m) - self.lo_m) / self.voxel_m).astype(np.int64)
        inside = np.all((cells >= 0) & (cells < self.dims), axis=1)
        nx, ny = self.dims[0], self.dims[1]
        flat = np.where(inside, cells[:, 0] + nx * (cells[:, 1] + ny * cells[:, 2]), 0)
        return flat, inside


class OccupancyGrid:
    """Mutable; :meth:`apply_scan` is the only update (one scan's rays at a time)."""

    def __init__(self, spec: GridSpec, cfg: MappingConfig, beam_half_angle_rad: float) -> None:
        self.spec = spec
        self.cfg = cfg
        self.tan_half = math.tan(beam_half_angle_rad)
        self.log_odds = np.zeros(spec.n_voxels, np.float32)
        self.seen = np.zeros(spec.n_voxels, np.bool_)

    def apply_scan(self, rays: Rays, body: tuple[F64, F64, F64] | None = None) -> None:
        """One scan's rays; ``body`` (p0 (C, 3), p1 (C, 3), radius (C,)): the arm's capsules at
        the scan pose, free space."""
        s = self.spec
        free_n, hit_n = carve_counts(
            rays.origin_m,
            rays.direction,
            rays.range_m,
            rays.slack_m,
            rays.carves,
            rays.hit,
            np.asarray(s.lo_m),
            s.voxel_m,
            np.asarray(s.dims, np.int64),
            self.tan_half,
            self.cfg.carve_min_range_m,
        )
        touched = (free_n > 0) | (hit_n > 0)
        delta = hit_n.astype(np.float32) * L_HIT + free_n.astype(np.float32) * L_MISS
        self.log_odds[touched] = np.clip(self.log_odds[touched] + delta[touched], L_MIN, L_MAX)
        self.seen |= touched
        if body is not None:
            inside = self.capsule_voxels(*body)
            self.log_odds[inside] = L_MIN
            self.seen[inside] = True

    def capsule_voxels(self, p0_m: F64, p1_m: F64, radius_m: F64) -> I64:
        """Flat indices of the voxels whose whole extent lies inside one of the capsules."""
        s = self.spec
        half_diag = 0.5 * math.sqrt(3.0) * s.voxel_m
        found = []
        for a, b, r in zip(
            np.atleast_2d(p0_m), np.atleast_2d(p1_m), np.ravel(radius_m), strict=True
        ):
            lo = np.floor((np.minimum(a, b) - r - s.lo_m) / s.voxel_m).astype(int).clip(0)
            hi = np.minimum(
                np.floor((np.maximum(a, b) + r - s.lo_m) / s.voxel_m).astype(int),
                np.asarray(s.dims) - 1,
            )
            if np.any(hi < lo):
                continue
            axes = [np.arange(lo[k], hi[k] + 1) for k in range(3)]
            iz, iy, ix = np.meshgrid(axes[2], axes[1], axes[0], indexing="ij")
            flat = (ix + s.dims[0] * (iy + s.dims[1] * iz)).ravel()
            c = s.centres_m(flat)
            ab = b - a
            t = np.clip((c - a) @ ab / max(float(ab @ ab), 1e-18), 0.0, 1.0)
            d = np.linalg.norm(c - (a + t[:, None] * ab), axis=1)
            found.append(flat[d + half_diag <= r])
        return np.unique(np.concatenate(found)) if found else np.empty(0, np.int64)

    # ---- reading it --------------------------------------------------------------------------
    def states(self) -> NDArray[np.int8]:
        """(n_voxels,) FREE, OCCUPIED or UNKNOWN."""
        out = np.full(self.spec.n_voxels, UNKNOWN, np.int8)
        out[self.seen & (self.log_odds > 0)] = OCCUPIED
        out[self.seen & (self.log_odds <= 0)] = FREE
        return out

    def unknown_mask(self) -> Bools:
        """(nx, ny, nz) True where nothing was ever observed (x fastest in the flat index)."""
        s = self.spec
        out: Bools = ~self.seen.reshape(s.dims[2], s.dims[1], s.dims[0]).transpose(2, 1, 0)
        return out

    def counts(self) -> dict[str, int]:
        st = self.states()
        return {
            "free": int(np.count_nonzero(st == FREE)),
            "occupied": int(np.count_nonzero(st == OCCUPIED)),
            "unknown": int(np.count_nonzero(st == UNKNOWN)),
        }

    def copy(self) -> OccupancyGrid:
        out = OccupancyGrid(self.spec, self.cfg, 0.0)
        out.tan_half = self.tan_half
        out.log_odds, out.seen = self.log_odds.copy(), self.seen.copy()
        return out

    @property
    def nbytes(self) -> int:
        return int(self.log_odds.nbytes + self.seen.nbytes)
