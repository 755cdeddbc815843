"""The live map (``[mapping]``, mapping/occupancy.py and mapping/livemap.py): the workspace's
voxel grid, how rays carve it, and when a map point counts as stale. Defaults in code; a
``[mapping]`` table in a ``--config`` file overrides them."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, model_validator

Vec3 = tuple[float, float, float]


class MappingConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    # the active map is built from every complete scan, newest last, each ray carving free
    # space (false: the old behaviour, the union of the chosen scans)
    live: bool = True
    # the workspace's voxel grid (base frame): free / occupied / unknown per voxel
    lo_m: Vec3 = (-0.8, -0.8, 0.0)
    hi_m: Vec3 = (0.9, 0.8, 1.0)
    voxel_m: Annotated[float, Field(ge=0.005, le=0.1)] = 0.02
    # a ray carves from here on: nearer than the sensor's minimum range nothing is observed
    carve_min_range_m: Annotated[float, Field(ge=0.0, le=0.5)] = 0.10
    # readings nearer than this carve nothing: under 7.5 cm the GP2D12's output folds back and
    # a target 0..7 cm away reads as up to ~24 cm (HARDWARE.md 3.1, sim/range_sensor.py)
    fold_back_m: Annotated[float, Field(ge=0.0, le=0.8)] = 0.25
    # free space ends this far before the reading: range_sigmas sigma of the distance error
    # (guard.range_noise_v through the curve's slope) plus this
    carve_slack_m: Annotated[float, Field(ge=0.0, le=0.1)] = 0.01
    # a point is stale when at least this many newer rays whose beam contained it read past it
    stale_min_rays: Annotated[int, Field(ge=1, le=50)] = 2
    # ... and the newer contradictions outnumber the newer confirmations by this factor
    stale_ratio: Annotated[float, Field(ge=1.0, le=20.0)] = 2.0
    # at most this many newest complete scans make the live map
    max_scans: Annotated[int, Field(ge=1, le=1000)] = 64
    # removed points stay visible in the 3D view this long
    removed_visible_s: Annotated[float, Field(ge=0, le=3600)] = 60.0

    @model_validator(mode="after")
    def _box(self) -> MappingConfig:
        if any(h <= lo for lo, h in zip(self.lo_m, self.hi_m, strict=True)):
            raise ValueError("mapping.hi_m must exceed mapping.lo_m on every axis")
        cells = 1
        for lo, h in zip(self.lo_m, self.hi_m, strict=True):
            cells *= int((h - lo) / self.voxel_m) + 1
        if cells > 8_000_000:
            raise ValueError("the mapping grid has more than 8 M voxels: raise voxel_m")
        return self
