"""`/api/v1/state`: the twin's state, or 304 when the caller already has this version."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Header, Query
from fastapi.responses import Response

from services.twin_state.api.deps import ETAG, TwinDep, ViewerDep, etag
from shared.schemas import TwinState

router = APIRouter(prefix="/api/v1", tags=["state"])


@router.get("/state", response_model=TwinState, responses={304: {"description": "no newer"}})
async def get_state(
    svc: TwinDep,
    who: ViewerDep,
    since: Annotated[int | None, Query(ge=0, description="only if newer than this")] = None,
    if_none_match: Annotated[str | None, Header()] = None,
) -> Response:
    version = svc.model.version
    known = since
    if if_none_match is not None and known is None:
        m = ETAG.match(if_none_match)
        known = int(m.group(1)) if m else None
    if known is not None and version <= known:
        return Response(status_code=304, headers={"ETag": etag(version)})
    snap = svc.model.snapshot()
    return Response(
        snap.model_dump_json(), media_type="application/json", headers={"ETag": etag(snap.version)}
    )
