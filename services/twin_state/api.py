"""REST, WebSocket, the page and /metrics on one FastAPI app; the bus lives in its lifespan."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import re
from collections.abc import AsyncIterator, Callable
from pathlib import Path
from typing import Annotated

from fastapi import Depends, FastAPI, Header, HTTPException, Query, Request, WebSocket
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from prometheus_client import make_asgi_app
from pydantic import BaseModel, ConfigDict, Field

from services.twin_state import metrics
from services.twin_state.auth import Principal, TokenBook, bearer
from services.twin_state.console import run_console
from services.twin_state.events import Event, EventLog, async_url
from services.twin_state.service import CommandError, TwinService
from services.twin_state.settings import Role, TwinSettings
from services.twin_state.ws import RenderLog, RenderStats, serve_ws
from shared.armmodel.geometry import ArmGeometry
from shared.armmodel.scene import Scene
from shared.errors import AuthRefused
from shared.logs import event
from shared.runner import make_bus
from shared.schemas import ArmJoints, ArmReply, EStop, Mode, TwinMode, TwinState
from shared.settings import BusSettings

log = logging.getLogger("greentwin.twin.api")
WEB_DIR = Path(__file__).resolve().parent / "web"
_ETAG = re.compile(r'^\s*(?:W/)?"?(\d{1,20})"?\s*$')


class _Body(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False)


class ModeRequest(_Body):
    mode: Mode


class ArmTargetRequest(_Body):
    joints: ArmJoints
    arm: Annotated[str, Field(pattern=r"^[A-Za-z0-9_.-]{1,64}$")] | None = None
    ttl_ms: Annotated[int, Field(ge=50, le=10_000)] | None = None


class ArmTargetResponse(BaseModel):
    correlation_id: str
    outcome: str
    reply: ArmReply | None


class EStopRequest(_Body):
    engaged: bool
    reason: Annotated[str, Field(max_length=256)] = ""
    arm: Annotated[str, Field(pattern=r"^[A-Za-z0-9_.-]{1,64}$")] | None = None


def _svc(request: Request) -> TwinService:
    svc: TwinService = request.app.state.svc
    return svc


def _refuse(status: int, reason: str, detail: str, **headers: str) -> HTTPException:
    metrics.HTTP_REFUSED.labels(reason).inc()
    return HTTPException(status, detail=detail, headers=headers or None)


def require(role: Role) -> Callable[..., Principal]:
    """A dependency: the caller's principal, with at least `role`."""

    def dep(request: Request, authorization: Annotated[str | None, Header()] = None) -> Principal:
        book: TokenBook = request.app.state.tokens
        who = book.lookup(bearer(authorization))
        if who is None:
            raise _refuse(
                401, "auth", "a valid bearer token is needed", **{"WWW-Authenticate": "Bearer"}
            )
        if not who.may(role):
            raise _refuse(403, "role", f"this needs the {role} role (you are {who.role})")
        return who

    return dep


def _etag(version: int) -> str:
    return f'"{version}"'


def _parse_etag(value: str) -> int:
    m = _ETAG.match(value)
    if m is None:
        raise _refuse(400, "bad_if_match", 'If-Match must be a version, e.g. "123"')
    return int(m.group(1))


def _command_error(exc: CommandError) -> HTTPException:
    return _refuse(exc.status, exc.reason, exc.detail)


def create_app(
    settings: TwinSettings,
    bus_settings: BusSettings | None = None,
    *,
    tokens: dict[str, Role] | None = None,
    on_fatal: Callable[[BaseException], None] | None = None,
) -> FastAPI:
    """The twin's whole HTTP surface. The bus is made and run inside the lifespan."""
    book = TokenBook(tokens if tokens is not None else settings.token_roles())
    web_dir = settings.web_dir or WEB_DIR

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        db = settings.database_url.get_secret_value() if settings.database_url else None
        events = EventLog(async_url(db, settings.db_path))
        await events.open()
        bus = make_bus("twin_state", bus_settings or BusSettings(), settings)
        svc = TwinService(settings, bus, events)
        svc.register()
        app.state.svc = svc
        app.state.bus = bus

        async def hold_session() -> None:
            async with bus:
                await asyncio.Future()  # until the lifespan ends (or the session fails)

        tasks = [
            asyncio.create_task(hold_session(), name="twin_state.mqtt"),
            asyncio.create_task(svc.run(), name="twin_state.body"),
        ]
        if settings.serial_port:
            tasks.append(
                asyncio.create_task(
                    run_console(svc, settings.serial_port, settings.serial_baud),
                    name="twin_state.console",
                )
            )

        def done(task: asyncio.Task[None]) -> None:
            if task.cancelled():
                return
            exc = task.exception()
            if exc is not None:
                if not isinstance(exc, AuthRefused):
                    event(log, logging.ERROR, "task_failed", task=task.get_name(), error=str(exc))
                if on_fatal is not None:
                    on_fatal(exc)

        for t in tasks:
            t.add_done_callback(done)
        event(log, logging.INFO, "twin_started", event_log=events.dialect, tokens=len(book))
        try:
            yield
        finally:
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
            await events.close()

    app = FastAPI(
        title="greentwin twin_state",
        version="1",
        description="The digital twin's state, modes and arm targets (paper sections 4.1, 4.3).",
        lifespan=lifespan,
        docs_url=None,  # served below from the local swagger-ui-dist (no CDN)
        redoc_url=None,
    )
    app.state.tokens = book
    app.state.render = RenderLog()
    app.mount("/metrics", make_asgi_app())

    @app.exception_handler(RequestValidationError)
    async def _invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
        metrics.HTTP_REFUSED.labels("validation").inc()
        errors = [
            {"loc": [str(p) for p in e.get("loc", ())], "msg": str(e.get("msg", ""))}
            for e in exc.errors()
        ][:20]
        return JSONResponse({"detail": errors}, status_code=422)

    viewer = Depends(require("viewer"))
    operator = Depends(require("operator"))
    admin = Depends(require("admin"))

    @app.get("/healthz")
    async def healthz(request: Request) -> JSONResponse:
        svc = _svc(request)
        ok = svc.bus.connected.is_set() and svc.ready.is_set()
        body = {"ok": ok, "mqtt": svc.bus.connected.is_set(), "mode": svc.model.mode}
        return JSONResponse(body, status_code=200 if ok else 503)

    @app.get(
        "/api/v1/state", response_model=TwinState, responses={304: {"description": "no newer"}}
    )
    async def get_state(
        request: Request,
        who: Principal = viewer,
        since: Annotated[int | None, Query(ge=0, description="only if newer than this")] = None,
        if_none_match: Annotated[str | None, Header()] = None,
    ) -> Response:
        svc = _svc(request)
        version = svc.model.version
        known = since
        if if_none_match is not None and known is None:
            m = _ETAG.match(if_none_match)
            known = int(m.group(1)) if m else None
        if known is not None and version <= known:
            return Response(status_code=304, headers={"ETag": _etag(version)})
        snap = svc.model.snapshot()
        return Response(
            snap.model_dump_json(),
            media_type="application/json",
            headers={"ETag": _etag(snap.version)},
        )

    @app.get("/api/v1/mode", response_model=TwinMode)
    async def get_mode(request: Request, who: Principal = viewer) -> Response:
        msg = _svc(request).model.mode_message()
        return Response(
            msg.model_dump_json(),
            media_type="application/json",
            headers={"ETag": _etag(msg.version)},
        )

    @app.put("/api/v1/mode", response_model=TwinMode, responses={412: {}, 428: {}})
    async def put_mode(
        request: Request,
        body: ModeRequest,
        who: Principal = admin,
        if_match: Annotated[str | None, Header(description='the mode version, e.g. "123"')] = None,
    ) -> Response:
        if if_match is None:
            raise _refuse(428, "no_if_match", "send If-Match with the mode version (GET its ETag)")
        version = _parse_etag(if_match)
        try:
            msg = await _svc(request).set_mode(body.mode, who, version)
        except CommandError as exc:
            raise _command_error(exc) from None
        return Response(
            msg.model_dump_json(),
            media_type="application/json",
            headers={"ETag": _etag(msg.version)},
        )

    @app.post("/api/v1/arm/target", response_model=ArmTargetResponse, responses={409: {}, 504: {}})
    async def post_target(
        request: Request, body: ArmTargetRequest, who: Principal = operator
    ) -> JSONResponse:
        try:
            res = await _svc(request).arm_target(body.joints, who, body.arm, body.ttl_ms)
        except CommandError as exc:
            raise _command_error(exc) from None
        out = ArmTargetResponse(
            correlation_id=res.target.correlation_id,
            outcome=res.reply.outcome if res.reply else "timeout",
            reply=res.reply,
        )
        return JSONResponse(out.model_dump(mode="json"), status_code=200 if res.reply else 504)

    @app.get("/api/v1/arm/model", response_model=ArmGeometry)
    async def arm_model(request: Request, who: Principal = viewer) -> ArmGeometry:
        return _svc(request).physics.geometry  # the arm's MJCF, for the page's 3D arm

    @app.get("/api/v1/scene", response_model=Scene)
    async def scene(request: Request, who: Principal = viewer) -> Scene:
        return _svc(request).physics.scene  # the greenhouse layout the guard checks

    @app.post("/api/v1/arm/estop", response_model=EStop)
    async def post_estop(request: Request, body: EStopRequest, who: Principal = operator) -> EStop:
        try:
            return await _svc(request).estop(body.engaged, body.reason, who, body.arm)
        except CommandError as exc:
            raise _command_error(exc) from None

    @app.get("/api/v1/history", response_model=list[Event])
    async def history(
        request: Request,
        who: Principal = viewer,
        limit: Annotated[int, Query(ge=1, le=1000)] = 100,
        kind: Annotated[str | None, Query(pattern=r"^[a-z_]{1,32}$")] = None,
        before_id: Annotated[int | None, Query(ge=1)] = None,
    ) -> list[Event]:
        try:
            return await _svc(request).events.query(limit=limit, kind=kind, before_id=before_id)
        except Exception as exc:
            event(log, logging.WARNING, "event_log_failed", error=str(exc)[:200])
            raise _refuse(503, "event_log", "the event log is not reachable") from None

    @app.get("/api/v1/render", response_model=RenderStats)
    async def render(request: Request, who: Principal = viewer) -> RenderStats:
        stats: RenderStats = request.app.state.render.stats()
        return stats

    @app.websocket("/api/v1/ws")
    async def ws(websocket: WebSocket, token: str | None = None) -> None:
        await serve_ws(websocket, book, token)

    swagger = web_dir / "node_modules" / "swagger-ui-dist"

    @app.get("/docs", include_in_schema=False)
    async def docs() -> Response:
        if not swagger.exists():  # npm ci not run: the stock page (it needs the internet)
            return get_swagger_ui_html(openapi_url="/openapi.json", title=app.title)
        return get_swagger_ui_html(
            openapi_url="/openapi.json",
            title=app.title,
            swagger_js_url="/vendor/swagger/swagger-ui-bundle.js",
            swagger_css_url="/vendor/swagger/swagger-ui.css",
            swagger_favicon_url="/vendor/swagger/favicon-32x32.png",
        )

    @app.get("/", include_in_schema=False)
    async def index() -> Response:
        page = web_dir / "index.html"
        if not page.exists():
            return JSONResponse({"detail": "the web page is not installed"}, status_code=404)
        return FileResponse(page, headers={"Cache-Control": "no-store"})

    if web_dir.exists():
        app.mount("/static", StaticFiles(directory=web_dir), name="static")
    three = web_dir / "node_modules" / "three" / "build"
    if three.exists():
        app.mount("/vendor/three", StaticFiles(directory=three), name="three")
    if swagger.exists():
        app.mount("/vendor/swagger", StaticFiles(directory=swagger), name="swagger")
    return app
