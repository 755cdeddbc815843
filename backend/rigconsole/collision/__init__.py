"""Collision model of the arm and clearance queries against the scanned world.

- :class:`CapsuleModel`: the arm's capsules placed by forward kinematics, self-clearance.
- :class:`CollisionWorld` / :class:`WorldHolder`: the scanned cloud (plus an optional floor) as
  an immutable query structure, rebuilt in the background and swapped atomically.
- :func:`clearance_brute`: the reference every fast query is tested against.
"""

from rigconsole.collision.capsules import (
    CapsuleModel,
    point_segment_distance,
    segment_segment_distance,
)
from rigconsole.collision.clearance import ClearanceResult, VoxelGrid, clearance_brute
from rigconsole.collision.world import (
    DEFAULT_HORIZON_M,
    CollisionWorld,
    UnknownSpace,
    WorldHolder,
    WorldSettings,
    build_grid,
    warmup,
)

__all__ = [
    "DEFAULT_HORIZON_M",
    "CapsuleModel",
    "ClearanceResult",
    "CollisionWorld",
    "UnknownSpace",
    "VoxelGrid",
    "WorldHolder",
    "WorldSettings",
    "build_grid",
    "clearance_brute",
    "point_segment_distance",
    "segment_segment_distance",
    "warmup",
]
