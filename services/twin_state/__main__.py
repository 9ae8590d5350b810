"""`python -m services.twin_state [--dev] [--host H] [--port P]`: the bus, REST, WebSocket
and the 3D page in one process, run by the shared runner (uvicorn inside the service body).

Without tokens (`GREENTWIN_TWIN_TOKENS`) it refuses to start; `--dev` makes one token per role
and prints them. Exit status 2: refused broker login, an invalid setting, no/invalid tokens,
or the HTTP port cannot be had.
"""

from __future__ import annotations

import logging
import re
import secrets
import sys

from services.twin_state.settings import Role, TwinSettings
from shared.armmodel.scene import SceneError, load_scene
from shared.runner import run_service, service_app

_TOKEN_IN_URL = re.compile(r"(token=)[^&\s\"]+")


class RedactTokens(logging.Filter):
    """uvicorn logs each WebSocket path, `?token=` included: blank the token out."""

    def filter(self, record: logging.LogRecord) -> bool:
        if isinstance(record.args, tuple):
            record.args = tuple(
                _TOKEN_IN_URL.sub(r"\1***", a) if isinstance(a, str) else a for a in record.args
            )
        if isinstance(record.msg, str):
            record.msg = _TOKEN_IN_URL.sub(r"\1***", record.msg)
        return True


def tokens_of(settings: TwinSettings) -> dict[str, Role] | None:
    try:
        tokens = settings.token_roles()
    except ValueError as exc:
        print(f"twin_state: GREENTWIN_TWIN_TOKENS is not valid: {exc}", file=sys.stderr)
        return None
    if tokens:
        return tokens
    if not settings.dev:
        print(
            'twin_state: no tokens configured; set GREENTWIN_TWIN_TOKENS=\'{"<token>": "admin"}\''
            " (viewer/operator/admin) or start with --dev to generate some",
            file=sys.stderr,
        )
        return None
    roles: tuple[Role, ...] = ("viewer", "operator", "admin")
    made: dict[str, Role] = {secrets.token_urlsafe(24): r for r in roles}
    for token, role in made.items():
        print(f"twin_state --dev token {role}: {token}", file=sys.stderr, flush=True)
    return made


def start(settings: TwinSettings) -> int:
    tokens = tokens_of(settings)
    if tokens is None:
        return 2
    try:
        load_scene(settings.scene_file)  # a bad greenhouse layout stops here, not mid-run
    except SceneError as exc:
        print(f"twin_state: invalid configuration: {exc}", file=sys.stderr)
        return 2
    from services.twin_state.process import TwinProcess
    from services.twin_state.server import listen_socket

    host, port = settings.http_host, settings.http_port
    try:
        sock = listen_socket(host, port, settings.http_sndbuf)
    except OSError as exc:
        print(f"twin_state: cannot listen on {host}:{port}: {exc}", file=sys.stderr)
        return 2
    for name in ("uvicorn", "uvicorn.error", "uvicorn.access"):
        logging.getLogger(name).addFilter(RedactTokens())
    with sock:
        return run_service("twin_state", settings, TwinProcess(settings, tokens, sock))


app = service_app(
    "twin_state", TwinSettings, start, aliases={"--host": "http_host", "--port": "http_port"}
)

if __name__ == "__main__":
    app()
