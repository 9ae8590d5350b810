"""`/api/v1/mode`: read by any role; switched by an admin with `If-Match` (the mode version)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Header
from fastapi.responses import Response
from pydantic import BaseModel, ConfigDict

from services.twin_state.api.deps import (
    AdminDep,
    TwinDep,
    ViewerDep,
    command_error,
    etag,
    parse_etag,
    refuse,
)
from services.twin_state.service import CommandError
from shared.schemas import Mode, TwinMode

router = APIRouter(prefix="/api/v1", tags=["mode"])


class ModeRequest(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False)

    mode: Mode


def _mode_response(msg: TwinMode) -> Response:
    return Response(
        msg.model_dump_json(), media_type="application/json", headers={"ETag": etag(msg.version)}
    )


@router.get("/mode", response_model=TwinMode)
async def get_mode(svc: TwinDep, who: ViewerDep) -> Response:
    return _mode_response(svc.model.mode_message())


@router.put("/mode", response_model=TwinMode, responses={412: {}, 428: {}})
async def put_mode(
    body: ModeRequest,
    svc: TwinDep,
    who: AdminDep,
    if_match: Annotated[str | None, Header(description='the mode version, e.g. "123"')] = None,
) -> Response:
    if if_match is None:
        raise refuse(428, "no_if_match", "send If-Match with the mode version (GET its ETag)")
    version = parse_etag(if_match)
    try:
        msg = await svc.set_mode(body.mode, who, version)
    except CommandError as exc:
        raise command_error(exc) from None
    return _mode_response(msg)
