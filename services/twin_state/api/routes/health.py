"""`/healthz`: 200 when the broker session is up and the mode is known, else 503."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import JSONResponse

from services.twin_state.api.deps import TwinDep

router = APIRouter(tags=["health"])


@router.get("/healthz")
async def healthz(svc: TwinDep) -> JSONResponse:
    ok = svc.bus.connected.is_set() and svc.ready.is_set()
    body = {"ok": ok, "mqtt": svc.bus.connected.is_set(), "mode": svc.model.mode}
    return JSONResponse(body, status_code=200 if ok else 503)
