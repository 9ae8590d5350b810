"""`/api/v1/history`: the event log (mode switches, arm targets, e-stops), newest first."""

from __future__ import annotations

import logging
from typing import Annotated

from fastapi import APIRouter, Query

from services.twin_state.api.deps import TwinDep, ViewerDep, refuse
from services.twin_state.events import Event
from shared.logs import event

log = logging.getLogger("greentwin.twin.api")
router = APIRouter(prefix="/api/v1", tags=["history"])


@router.get("/history", response_model=list[Event])
async def history(
    svc: TwinDep,
    who: ViewerDep,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    kind: Annotated[str | None, Query(pattern=r"^[a-z_]{1,32}$")] = None,
    before_id: Annotated[int | None, Query(ge=1)] = None,
) -> list[Event]:
    try:
        return await svc.events.query(limit=limit, kind=kind, before_id=before_id)
    except Exception as exc:
        event(log, logging.WARNING, "event_log_failed", error=str(exc)[:200])
        raise refuse(503, "event_log", "the event log is not reachable") from None
