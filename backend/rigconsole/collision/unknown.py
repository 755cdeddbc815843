"""Distance to unknown space: a field precomputed off the control loop from the live map's
unknown voxels (mapping/occupancy.py), looked up in the guard's tick in well under a
microsecond per capsule.

The field holds, per voxel, the distance from its centre to the nearest unknown voxel's
centre (scipy's exact Euclidean distance transform; everything outside the grid counts as
unknown) minus sqrt(3) voxels: a point anywhere in the voxel is at least that far from every
point of every unknown voxel (half a diagonal each side). So the lookup under-estimates the
distance, the cautious direction. A capsule's distance is the smallest over samples of its axis
(at most half a voxel apart) less its radius and half the sample spacing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import distance_transform_edt

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]
Bools = NDArray[np.bool_]

_NO_NRT: dict[str, Any] = {"cache": True, "nogil": True, "error_model": "numpy", "_nrt": False}
_kernel: Any = numba.njit(**_NO_NRT)


def _lookup_py(
    field: F32, geo: F64, dims: NDArray[np.int64], x: float, y: float, z: float
) -> float:
    ix = math.floor((x - geo[0]) * geo[4])
    iy = math.floor((y - geo[1]) * geo[4])
    iz = math.floor((z - geo[2]) * geo[4])
    if ix < 0 or iy < 0 or iz < 0 or ix >= dims[0] or iy >= dims[1] or iz >= dims[2]:
        return 0.0
    return float(field[ix + dims[0] * (iy + dims[1] * iz)])


_lookup = _kernel(_lookup_py)


def _capsules_py(
    field: F32, geo: F64, dims: NDArray[np.int64], p0: F64, p1: F64, radius: F64, mask: Bools
) -> float:
    """The smallest distance (m) from any masked capsule's surface to unknown space."""
    best = math.inf
    half = 0.5 * geo[3]
    for c in range(p0.shape[0]):
        if not mask[c]:
            continue
        dx, dy, dz = p1[c, 0] - p0[c, 0], p1[c, 1] - p0[c, 1], p1[c, 2] - p0[c, 2]
        length = math.sqrt(dx * dx + dy * dy + dz * dz)
        n = max(1, math.ceil(length / half))
        for k in range(n + 1):
            t = k / n
            x, y, z = p0[c, 0] + t * dx, p0[c, 1] + t * dy, p0[c, 2] + t * dz
            d = _lookup(field, geo, dims, x, y, z) - radius[c] - 0.5 * length / n
            best = min(best, d)
    return best


_capsules = _kernel(_capsules_py)


@dataclass(frozen=True, eq=False)
class UnknownField:
    lo_m: tuple[float, float, float]
    voxel_m: float
    dims: NDArray[np.int64]
    field_m: F32  # flat, x fastest: a lower bound of the distance to unknown space
    unknown_voxels: int
    geo: F64  # lo x, y, z, voxel, 1 / voxel

    @classmethod
    def from_mask(
        cls, unknown: Bools, lo_m: tuple[float, float, float], voxel_m: float
    ) -> UnknownField:
        """``unknown`` (nx, ny, nz): True where nothing was ever observed."""
        mask = np.asarray(unknown, dtype=bool)
        padded = np.pad(~mask, 1, constant_values=False)  # outside the grid: unknown
        dist = distance_transform_edt(padded, sampling=voxel_m)[1:-1, 1:-1, 1:-1]
        bound = np.maximum(dist - math.sqrt(3.0) * voxel_m, 0.0)
        flat = np.ascontiguousarray(bound.transpose(2, 1, 0).ravel(), dtype=np.float32)
        dims = np.array(mask.shape, dtype=np.int64)
        geo = np.array([*lo_m, voxel_m, 1.0 / voxel_m], dtype=np.float64)
        lo = (float(lo_m[0]), float(lo_m[1]), float(lo_m[2]))
        return cls(lo, float(voxel_m), dims, flat, int(mask.sum()), geo)

    def capsule_distance_m(self, p0_m: F64, p1_m: F64, radius_m: F64, mask: Bools) -> float:
        """(C, 3), (C, 3), (C,), (C,) -> the smallest distance of the masked capsules to
        unknown space (<= 0: touching or inside it)."""
        return float(_capsules(self.field_m, self.geo, self.dims, p0_m, p1_m, radius_m, mask))

    def point_distance_m(self, points_m: F64) -> F64:
        """(N, 3) -> (N,) the field at each point (tests, the 3D view)."""
        pts = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
        out = np.array([_lookup(self.field_m, self.geo, self.dims, *p) for p in pts])
        return out

    @staticmethod
    def warmup() -> None:
        f = UnknownField.from_mask(np.ones((2, 2, 2), bool), (0.0, 0.0, 0.0), 0.1)
        z = np.zeros((1, 3))
        f.capsule_distance_m(z, z + 0.1, np.ones(1), np.ones(1, bool))
