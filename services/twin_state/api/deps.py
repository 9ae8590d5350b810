"""The API's typed dependencies: the service, the caller's principal by role, refusals.

As in FastAPI's full-stack template (`api/deps.py`): each is an `Annotated` alias, so a route
says `svc: TwinDep, who: OperatorDep` and nothing else.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from typing import Annotated

from fastapi import Depends, Header, HTTPException
from starlette.requests import HTTPConnection

from services.twin_state import metrics
from services.twin_state.auth import Principal, TokenBook, bearer
from services.twin_state.service import CommandError, TwinService
from services.twin_state.settings import Role
from services.twin_state.ws import RenderLog

ETAG = re.compile(r'^\s*(?:W/)?"?(\d{1,20})"?\s*$')


def refuse(status: int, reason: str, detail: str, **headers: str) -> HTTPException:
    """An HTTP refusal, counted by reason."""
    metrics.HTTP_REFUSED.labels(reason).inc()
    return HTTPException(status, detail=detail, headers=headers or None)


def command_error(exc: CommandError) -> HTTPException:
    return refuse(exc.status, exc.reason, exc.detail)


def etag(version: int) -> str:
    return f'"{version}"'


def parse_etag(value: str) -> int:
    m = ETAG.match(value)
    if m is None:
        raise refuse(400, "bad_if_match", 'If-Match must be a version, e.g. "123"')
    return int(m.group(1))


def get_twin(request: HTTPConnection) -> TwinService:
    svc: TwinService = request.app.state.svc
    return svc


def get_tokens(request: HTTPConnection) -> TokenBook:
    book: TokenBook = request.app.state.tokens
    return book


def get_render(request: HTTPConnection) -> RenderLog:
    render: RenderLog = request.app.state.render
    return render


TwinDep = Annotated[TwinService, Depends(get_twin)]
TokensDep = Annotated[TokenBook, Depends(get_tokens)]
RenderDep = Annotated[RenderLog, Depends(get_render)]


def require(role: Role) -> Callable[..., Principal]:
    """A dependency: the caller's principal, with at least `role`."""

    def dep(book: TokensDep, authorization: Annotated[str | None, Header()] = None) -> Principal:
        who = book.lookup(bearer(authorization))
        if who is None:
            raise refuse(
                401, "auth", "a valid bearer token is needed", **{"WWW-Authenticate": "Bearer"}
            )
        if not who.may(role):
            raise refuse(403, "role", f"this needs the {role} role (you are {who.role})")
        return who

    return dep


ViewerDep = Annotated[Principal, Depends(require("viewer"))]
OperatorDep = Annotated[Principal, Depends(require("operator"))]
AdminDep = Annotated[Principal, Depends(require("admin"))]
