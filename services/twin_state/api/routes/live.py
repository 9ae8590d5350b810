"""The live page's channels: `/api/v1/ws` (states out; render reports and arm targets in)
and `/api/v1/render` (the page's render times as the twin collected them)."""

from __future__ import annotations

from fastapi import APIRouter, WebSocket

from services.twin_state.api.deps import RenderDep, TokensDep, ViewerDep
from services.twin_state.ws import RenderStats, serve_ws

router = APIRouter(prefix="/api/v1", tags=["live"])


@router.get("/render", response_model=RenderStats)
async def render(stats: RenderDep, who: ViewerDep) -> RenderStats:
    return stats.stats()


@router.websocket("/ws")
async def ws(websocket: WebSocket, book: TokensDep, token: str | None = None) -> None:
    await serve_ws(websocket, book, token)
