"""The HTTP edge, before any route runs (a pure ASGI middleware):

- `/api/` requests need a known bearer token, checked on the headers alone: a request
  without one is answered 401 before a byte of its body is read;
- a body longer than `max_body` bytes is answered 413 (by its Content-Length at once, or as
  soon as a chunked body passes the limit);
- every response carries the security headers (CSP, X-Frame-Options DENY, nosniff,
  Referrer-Policy). Inline scripts are allowed only by hash (the page's import map, the
  docs page's start-up script).
"""

from __future__ import annotations

import base64
import hashlib
import json
import re
from collections.abc import Iterable

from fastapi import HTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from services.twin_state import metrics
from services.twin_state.auth import TokenBook, bearer

_INLINE_SCRIPT = re.compile(rb"<script(?![^>]*\bsrc=)[^>]*>(.*?)</script>", re.S)


def script_hashes(html: bytes) -> list[str]:
    """CSP sources for each inline script of a page (`'sha256-…'`)."""
    return [
        f"'sha256-{base64.b64encode(hashlib.sha256(body).digest()).decode()}'"
        for body in _INLINE_SCRIPT.findall(html)
    ]


def csp(script_sources: Iterable[str] = ()) -> str:
    scripts = " ".join(["'self'", *script_sources])
    return (
        "default-src 'self'; "
        f"script-src {scripts}; "
        "style-src 'self' 'unsafe-inline'; "
        "img-src 'self' data: blob:; "
        "connect-src 'self'; "
        "object-src 'none'; base-uri 'none'; form-action 'self'; frame-ancestors 'none'"
    )


def security_headers(script_sources: Iterable[str] = ()) -> list[tuple[bytes, bytes]]:
    return [
        (b"content-security-policy", csp(script_sources).encode()),
        (b"x-frame-options", b"DENY"),
        (b"x-content-type-options", b"nosniff"),
        (b"referrer-policy", b"no-referrer"),
    ]


class TooLarge(HTTPException):
    """Raised while a chunked body is read past the limit; FastAPI answers it 413."""

    def __init__(self, limit: int) -> None:
        metrics.HTTP_REFUSED.labels("too_large").inc()
        super().__init__(413, f"the body is limited to {limit} bytes")


class Edge:
    """Auth before the body, a body size limit, security headers."""

    def __init__(
        self, app: ASGIApp, *, tokens: TokenBook, max_body: int, script_sources: Iterable[str]
    ) -> None:
        self.app = app
        self.tokens = tokens
        self.max_body = max_body
        self.headers = security_headers(script_sources)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        async def send_with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                have = {k.lower() for k, _ in message.get("headers", [])}
                extra = [(k, v) for k, v in self.headers if k not in have]
                message = {**message, "headers": [*message.get("headers", []), *extra]}
            await send(message)

        headers = dict(scope.get("headers", []))
        path: str = scope.get("path", "")
        if path.startswith("/api/"):
            auth = headers.get(b"authorization", b"").decode("latin-1")
            if self.tokens.lookup(bearer(auth)) is None:
                metrics.HTTP_REFUSED.labels("auth").inc()
                await _answer(
                    send_with_headers,
                    401,
                    "a valid bearer token is needed",
                    [(b"www-authenticate", b"Bearer")],
                )
                return
        length = headers.get(b"content-length")
        if length is not None and (not length.isdigit() or int(length) > self.max_body):
            await self._too_large(send_with_headers)
            return
        seen = 0

        async def limited() -> Message:
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.max_body:
                    raise TooLarge(self.max_body)
            return message

        await self.app(scope, limited, send_with_headers)

    async def _too_large(self, send: Send) -> None:
        metrics.HTTP_REFUSED.labels("too_large").inc()
        await _answer(send, 413, f"the body is limited to {self.max_body} bytes")


async def _answer(
    send: Send, status: int, detail: str, headers: list[tuple[bytes, bytes]] | None = None
) -> None:
    body = json.dumps({"detail": detail}).encode()
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(body)).encode()),
                (b"connection", b"close"),
                *(headers or []),
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})
