"""The HTTP server: uvicorn run inside the service body, on a listening socket whose accepted
connections have a small send buffer.

Latest value wins all the way to the client: a WebSocket client that reads slowly should push
back on the twin within a few tens of kilobytes, so that its per-client slot coalesces states
instead of the kernel queueing megabytes of stale ones (Linux grows a socket's send buffer up
to tcp_wmem's maximum, 4 MiB, unless it is set). Accepted sockets inherit SO_SNDBUF and
TCP_NODELAY from the listening socket.
"""

from __future__ import annotations

import asyncio
import contextlib
import socket
from collections.abc import Iterator

import uvicorn
from starlette.types import ASGIApp


def listen_socket(host: str, port: int, sndbuf: int) -> socket.socket:
    """A bound, listening TCP socket (port 0 = any free one)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    if sndbuf:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, sndbuf)
    sock.bind((host, port))
    sock.listen(128)
    sock.setblocking(False)
    return sock


class Server(uvicorn.Server):
    """uvicorn inside a service body: the runner owns the signals (SIGTERM/SIGINT cancel the
    body, which then shuts the server down gracefully), so uvicorn installs none of its own.
    `up` is set once it listens."""

    def __init__(self, config: uvicorn.Config) -> None:
        super().__init__(config)
        self.up = asyncio.Event()

    async def startup(self, sockets: list[socket.socket] | None = None) -> None:
        await super().startup(sockets)
        if self.started:
            self.up.set()

    @contextlib.contextmanager
    def capture_signals(self) -> Iterator[None]:
        yield


def make_server(app: ASGIApp) -> Server:
    config = uvicorn.Config(
        app, log_config=None, access_log=False, ws_ping_interval=20.0, lifespan="off"
    )
    return Server(config)


async def serve(server: Server, sock: socket.socket) -> None:
    """Serve until `server.should_exit`; when cancelled, shut down gracefully (open requests
    and WebSockets are closed, not cut), then let the cancellation go on."""
    task = asyncio.create_task(server.serve(sockets=[sock]), name="twin_state.http")
    try:
        await asyncio.shield(task)
    except asyncio.CancelledError:
        server.should_exit = True
        with contextlib.suppress(Exception):
            await task
        raise
