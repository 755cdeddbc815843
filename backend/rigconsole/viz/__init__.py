"""The live 3D view (viser): the arm's capsule model, the map, the guard explained, scans and
planned paths, served behind the console's tokens.

- :class:`rigconsole.viz.service.VizService` (imports viser): the server and its update thread.
- :class:`NullViz`: ``rig.viz`` when the view is off; :class:`PlanView` the planner's seam.
- :mod:`rigconsole.api.viz_proxy`: the ``/viz/`` page and WebSocket proxy (auth, read-only).
"""

from rigconsole.viz.null import NullViz, PlanView

__all__ = ["NullViz", "PlanView"]


def start_viz(rig: object, *, enabled: bool, port: int) -> object | None:
    """Start the 3D view for ``rig`` (sets ``rig.viz``); None when disabled."""
    if not enabled:
        return None
    from rigconsole.viz.service import VizService

    viz = VizService(rig, port=port)  # type: ignore[arg-type]
    viz.start()
    rig.viz = viz  # type: ignore[attr-defined]
    return viz
