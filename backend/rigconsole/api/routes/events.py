"""GET /api/events: page through the event log."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from rigconsole.api.deps import ReaderDep, RigDep
from rigconsole.api.schemas import SQLITE_MAX_INT, EventOut, EventsPage

router = APIRouter(tags=["events"])


@router.get("/events", response_model=EventsPage)
def events(
    rig: RigDep,
    _role: ReaderDep,
    after_id: Annotated[
        int, Query(ge=0, le=SQLITE_MAX_INT, description="return events after this id")
    ] = 0,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    kind: Annotated[str | None, Query(max_length=64)] = None,
) -> EventsPage:
    page = rig.events.page(after_id=after_id, limit=limit, kind=kind)
    out = [EventOut(**e.__dict__) for e in page]
    return EventsPage(events=out, next_after_id=out[-1].id if out else after_id)
