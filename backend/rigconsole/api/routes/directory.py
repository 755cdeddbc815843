"""The rig directory: one console per rig, and a page listing them (``frontend/rigs.html``).
Each console can serve the list from its ``[directory]`` config, so any of them (or a plain
static copy) is the directory; nothing is relayed between consoles."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Request
from pydantic import BaseModel, Field

from rigconsole.api.deps import ReaderDep
from rigconsole.config import ConsoleConfig
from rigconsole.janus_config import RigLink

router = APIRouter(tags=["directory"])


class Directory(BaseModel):
    name: str = Field(description="this console's rig")
    rigs: list[RigLink] = Field(description="the rigs' consoles (directory.rigs)")


@router.get("/directory", response_model=Directory)
def directory(request: Request, _role: ReaderDep) -> dict[str, Any]:
    """The rigs' consoles this directory lists (config ``[directory]``)."""
    cfg: ConsoleConfig = request.app.state.config
    return {"name": cfg.directory.name, "rigs": [r.model_dump() for r in cfg.directory.rigs]}
