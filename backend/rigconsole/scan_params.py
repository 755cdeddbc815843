"""Scan parameters (``config/scan.toml``, ``[scan]``): defaults from config, overridable per
request. Angles in radians, speeds in rad/s; the PTU's own limits are checked when a scan starts.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

Angle = Annotated[float, Field(ge=-math.pi, le=math.pi, allow_inf_nan=False)]
# the PTU-D46 accepts 31..2902 positions/s at 0.0514 deg/position: 0.028..2.6 rad/s
PtuSpeed = Annotated[float, Field(ge=0.03, le=2.5, allow_inf_nan=False)]


class _Frozen(BaseModel):
    # strict: per-request overrides are not coerced ("0.3" is not a speed, 1 is not true)
    model_config = ConfigDict(frozen=True, extra="forbid", strict=True)


class MainScanParams(_Frozen):
    """A raster: continuous pan at constant tilt, then a tilt step and a pan back."""

    pan_min_rad: Angle = -1.309  # -75 deg
    pan_max_rad: Angle = 1.309  # +75 deg
    tilt_min_rad: Angle = -0.785  # -45 deg
    tilt_max_rad: Angle = 0.52  # +30 deg
    tilt_step_rad: Annotated[float, Field(ge=0.005, le=0.5)] = 0.0698  # 4 deg between rows
    # the fixed pan speed; readings come every sensor period (38.3 ms), so 0.3 rad/s puts them
    # 0.66 deg apart: 9 mm at the sensors' 80 cm
    pan_speed_rad_s: PtuSpeed = 0.3
    # adaptive pan speed: keep the same spacing *on the surface* as the fixed speed gives at
    # max range (faster at short range), and this fast where nothing is in range
    adaptive: bool = False
    adaptive_max_speed_rad_s: PtuSpeed = 0.85
    # cross scan: a second, vertical pass (columns cross_step_rad apart, tilting at the pan
    # speed); points of one pass with no point of the other within cross_radius_m are dropped
    cross: bool = False
    cross_step_rad: Annotated[float, Field(ge=0.005, le=0.5)] = 0.0698
    # repositioning between rows and columns
    reposition_speed_rad_s: PtuSpeed = 0.8

    @model_validator(mode="after")
    def _ordered(self) -> MainScanParams:
        if not self.pan_min_rad < self.pan_max_rad:
            raise ValueError("pan_min_rad must be below pan_max_rad")
        if not self.tilt_min_rad <= self.tilt_max_rad:
            raise ValueError("tilt_min_rad must not exceed tilt_max_rad")
        if self.adaptive_max_speed_rad_s < self.pan_speed_rad_s:
            raise ValueError("adaptive_max_speed_rad_s must be at least pan_speed_rad_s")
        return self


class LocalScanParams(_Frozen):
    """A narrow sector around the current PTU direction, step by step."""

    half_width_pan_rad: Annotated[float, Field(ge=0.0, le=0.8)] = 0.175  # +-10 deg
    half_width_tilt_rad: Annotated[float, Field(ge=0.0, le=0.8)] = 0.105  # +-6 deg
    step_rad: Annotated[float, Field(ge=0.005, le=0.3)] = 0.035  # 2 deg
    # readings per step; the mean of the 3 median values is kept (the old system's 5 or 7)
    repetitions: Literal[5, 7] = 5
    reposition_speed_rad_s: PtuSpeed = 0.8


class FilterParams(_Frozen):
    """Point filters, applied in this order: cross-scan, isolated points, sort."""

    # a point with fewer than outlier_min_neighbors other points within outlier_radius_m is
    # isolated and dropped (0 disables)
    outlier_radius_m: Annotated[float, Field(gt=0, le=0.5)] = 0.05
    outlier_min_neighbors: Annotated[int, Field(ge=0, le=50)] = 2
    # mixed readings at edges: a point whose sweep neighbours line up within this angle of its
    # beam is dropped (the beam straddled an edge); 0 disables
    veiling_min_angle_rad: Annotated[float, Field(ge=0, le=0.8)] = 0.26
    # cross scan: the radius within which the other pass must have a point
    cross_radius_m: Annotated[float, Field(gt=0, le=0.5)] = 0.04
    # sort points by measured distance from the sensors, nearest first (as the old system)
    sort_by_distance: bool = True


class ScanConfig(_Frozen):
    main: MainScanParams = MainScanParams()
    local: LocalScanParams = LocalScanParams()
    filters: FilterParams = FilterParams()
    # a scan gives up when the PTU does not finish a sweep within this factor of its planned
    # duration plus a second (a stuck or lost unit)
    sweep_timeout_factor: Annotated[float, Field(ge=1.5, le=20)] = 3.0
    # a scan that reached its end but sampled less than this fraction of its pattern at the
    # planned density ends "incomplete" (mapping/coverage.py) and can be resumed
    min_coverage: Annotated[float, Field(ge=0.0, le=1.0)] = 0.9


ScanKind = Literal["main", "local"]
