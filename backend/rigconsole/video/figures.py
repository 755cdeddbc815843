"""What the rest of the console sees of the video service (no aiortc import needed)."""

from __future__ import annotations

from typing import Any, Protocol


class VideoFigures(Protocol):
    def stats(self) -> dict[str, Any]:
        """The stream's live figures: the ``video`` key of ``/api/state``."""
        ...
