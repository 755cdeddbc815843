"""The flight recorder (``config/recorder.toml``, ``[recorder]``): where recordings go, when a
file rotates, how many are kept, what is recorded. Validated at start like every config file."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

MIB = 1024 * 1024


class RecorderConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    # record from start-up (false: only after POST /api/recording {"active": true})
    enabled: bool = True
    # the data directory: relative paths are beside the database (storage.db_path)
    directory: str = "recordings"
    # a file ends and the next begins past this size or this age
    max_file_bytes: Annotated[int, Field(ge=1 * MIB, le=64 * 1024 * MIB)] = 512 * MIB
    max_file_s: Annotated[float, Field(ge=10, le=86400)] = 900.0
    # retention, applied at every rotation and at start: the oldest files go first
    max_total_bytes: Annotated[int, Field(ge=1 * MIB)] = 20 * 1024 * MIB
    max_age_s: Annotated[float, Field(ge=60)] = 14 * 86400
    max_files: Annotated[int, Field(ge=1, le=100_000)] = 1000
    # the chunk in progress is written out at least this often: a process killed with -9
    # loses at most this much (plus what sat in the queue)
    flush_interval_s: Annotated[float, Field(gt=0, le=60)] = 1.0
    chunk_bytes: Annotated[int, Field(ge=64 * 1024, le=64 * MIB)] = 4 * MIB
    # the servo state is read from the core's snapshot at this rate (each core tick once)
    state_rate_hz: Annotated[float, Field(ge=1, le=1000)] = 100.0
    # transforms of every frame (/tf) at this rate
    tf_rate_hz: Annotated[float, Field(ge=1, le=1000)] = 30.0
    # both camera streams: the H.264 packets already encoded for WebRTC. "viewers": while
    # anyone watches (no encoding of its own); "always": also with no viewer (keeps both
    # encoders running, about a fifth of a core at 800x600); "off"
    video: Literal["viewers", "always", "off"] = "viewers"
    # the writer's queue: beyond this many pending messages new ones are dropped and counted
    queue_max: Annotated[int, Field(ge=100, le=1_000_000)] = 20_000
