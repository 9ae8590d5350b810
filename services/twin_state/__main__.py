"""`python -m services.twin_state [--dev] [--host H] [--port P]`: the bus, REST, WebSocket
and the 3D page in one process (uvicorn; the bus runs in the app's lifespan).

Without tokens (`GREENTWIN_TWIN_TOKENS`) it refuses to start; `--dev` makes one token per role
and prints them. Exit status 2: refused broker login or no/invalid tokens.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import re
import secrets
import signal
import sys
from collections.abc import Iterator
from typing import Any

from services.twin_state.settings import Role, TwinSettings
from shared.armmodel.scene import SceneError, load_scene
from shared.errors import AuthRefused
from shared.logs import event, setup_logging

log = logging.getLogger("greentwin.twin")
_SIGNALS = (signal.SIGINT, signal.SIGTERM)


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


def _tokens(settings: TwinSettings, dev: bool) -> dict[str, Role] | None:
    try:
        tokens = settings.token_roles()
    except ValueError as exc:
        print(f"twin_state: GREENTWIN_TWIN_TOKENS is not valid: {exc}", file=sys.stderr)
        return None
    if tokens:
        return tokens
    if not dev:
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


def _server_class() -> type[Any]:
    import uvicorn

    class Server(uvicorn.Server):
        """uvicorn re-raises SIGTERM/SIGINT after a graceful shutdown (the process then dies
        by the signal); like every other service, the twin exits 0 after a clean stop."""

        @contextlib.contextmanager
        def capture_signals(self) -> Iterator[None]:
            previous = {s: signal.signal(s, self.handle_exit) for s in _SIGNALS}
            try:
                yield
            finally:
                for s, handler in previous.items():
                    signal.signal(s, handler)

    return Server


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m services.twin_state", description=__doc__)
    parser.add_argument("--dev", action="store_true", help="generate and print tokens")
    parser.add_argument("--host", help="HTTP address (default GREENTWIN_TWIN_HTTP_HOST)")
    parser.add_argument("--port", type=int, help="HTTP port (default GREENTWIN_TWIN_HTTP_PORT)")
    args = parser.parse_args(argv)
    settings = TwinSettings()
    setup_logging("twin_state", settings.log_level, settings.log_format)
    for name in ("uvicorn", "uvicorn.error", "uvicorn.access"):
        logging.getLogger(name).addFilter(RedactTokens())
    tokens = _tokens(settings, args.dev)
    if tokens is None:
        return 2
    try:
        load_scene(settings.scene_file)  # a bad greenhouse layout stops here, not mid-run
    except SceneError as exc:
        print(f"twin_state: invalid configuration: {exc}", file=sys.stderr)
        return 2

    import uvicorn

    from services.twin_state.api import create_app
    from services.twin_state.server import listen_socket

    _Server = _server_class()
    fatal: list[BaseException] = []
    server: Any = None

    def on_fatal(exc: BaseException) -> None:
        fatal.append(exc)
        if server is not None:
            server.should_exit = True

    app = create_app(settings, tokens=tokens, on_fatal=on_fatal)
    host = args.host or settings.http_host
    port = args.port if args.port is not None else settings.http_port
    try:
        sock = listen_socket(host, port, settings.http_sndbuf)
    except OSError as exc:
        print(f"twin_state: cannot listen on {host}:{port}: {exc}", file=sys.stderr)
        return 2
    event(log, logging.INFO, "http_listening", host=host, port=sock.getsockname()[1])
    config = uvicorn.Config(
        app,
        log_config=None,
        access_log=False,
        ws_ping_interval=20.0,
        lifespan="on",
    )
    server = _Server(config)
    asyncio.run(server.serve(sockets=[sock]))
    if fatal:
        if isinstance(fatal[0], AuthRefused):
            print(
                f"twin_state: {fatal[0]} (check GREENTWIN_TWIN_MQTT_USERNAME/PASSWORD)",
                file=sys.stderr,
            )
        return 2
    event(log, logging.INFO, "stopped", service="twin_state")
    return 0


if __name__ == "__main__":
    sys.exit(main())
