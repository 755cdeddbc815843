"""What the rest of the console sees of the 3D view, without importing viser."""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray


class PlanView(Protocol):
    """``rig.viz``: the planner shows a path before it runs and clears it after."""

    def show_plan(self, q_waypoints_rad: NDArray[np.float64]) -> None: ...

    def clear_plan(self) -> None: ...

    def show_removed(self, points_m: NDArray[np.float64]) -> None: ...


class NullViz:
    """``rig.viz`` when the 3D view is off (RIGCONSOLE_VIZ=0): every call is a no-op."""

    enabled = False

    def show_plan(self, q_waypoints_rad: NDArray[np.float64]) -> None:
        return None

    def clear_plan(self) -> None:
        return None

    def show_removed(self, points_m: NDArray[np.float64]) -> None:
        return None

    def stats(self) -> dict[str, Any]:
        return {"enabled": False}
