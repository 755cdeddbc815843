"""Request limits (``config/limits.toml``, ``[limits]``): body sizes and per-client rate limits
on the commands that cost (scans, plans, gotos, imports). Validated at start like every config
file: a bad value is refused with the file, the field and the reason."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, model_validator

KIB = 1024
MIB = 1024 * KIB


class RateLimit(BaseModel):
    """A token bucket per client (credential + address): ``burst`` requests at once, then
    ``per_s`` more every second."""

    model_config = ConfigDict(frozen=True, extra="forbid", strict=True)

    burst: Annotated[int, Field(ge=1, le=10_000)]
    per_s: Annotated[float, Field(gt=0, le=1000)]


class RateLimits(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", strict=True)

    # POST /api/scans: a scan holds the arm and the PTU for tens of seconds
    scans: RateLimit = RateLimit(burst=10, per_s=0.5)
    # POST /api/plans: up to planning.time_budget_s of a planner thread each
    plans: RateLimit = RateLimit(burst=20, per_s=2.0)
    # POST /api/robot/goto: a plan, then motion
    goto: RateLimit = RateLimit(burst=20, per_s=2.0)
    # POST /api/scans/import: parsing up to max_import_bytes and a database write
    imports: RateLimit = RateLimit(burst=10, per_s=0.5)


class LimitsConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", strict=True)

    # every request body (JSON commands are a few hundred bytes; an SDP offer some kB)
    max_body_bytes: Annotated[int, Field(ge=4 * KIB, le=64 * MIB)] = 1 * MIB
    # POST /api/scans/import: a 3dmapdata.txt of 1e6 points is about 60 MB
    max_import_bytes: Annotated[int, Field(ge=4 * KIB, le=1024 * MIB)] = 128 * MIB
    rate_limits: RateLimits = RateLimits()

    @model_validator(mode="after")
    def _import_at_least_body(self) -> LimitsConfig:
        if self.max_import_bytes < self.max_body_bytes:
            raise ValueError("max_import_bytes must be at least max_body_bytes")
        return self
