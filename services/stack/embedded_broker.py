"""An MQTT broker in Python (amqtt) for machines where Mosquitto cannot be installed.

A demo convenience, not a deployment: it speaks MQTT 3.1.1 only (so no message expiry:
services run with `GREENTWIN_MQTT_PROTOCOL=3.1.1`), listens on 127.0.0.1 only, and has no
users or ACLs. `greentwin up` uses it only when no Mosquitto binary is found.
Run as `python -m services.stack.embedded_broker --port N`.
"""

from __future__ import annotations

import asyncio
import signal
import subprocess
import sys
from typing import Annotated, Any

import typer

from services.stack.broker import BrokerError, end_process, free_port, wait_listening


def amqtt_available() -> bool:
    try:
        import amqtt  # noqa: F401
    except ImportError:
        return False
    return True


def _config(port: int) -> dict[str, Any]:
    return {
        "listeners": {"default": {"type": "tcp", "bind": f"127.0.0.1:{port}"}},
        "plugins": {"amqtt.plugins.authentication.AnonymousAuthPlugin": {"allow_anonymous": True}},
    }


async def serve(port: int) -> None:
    from amqtt.broker import Broker

    broker = Broker(_config(port))
    await broker.start()
    try:
        await asyncio.Event().wait()
    finally:
        await broker.shutdown()


class EmbeddedBroker:
    """The embedded broker in a child process, with MosquittoBroker's start/stop shape."""

    def __init__(self, port: int | None = None) -> None:
        self.host = "127.0.0.1"
        self.port = port or free_port()
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self, timeout: float = 15.0) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "services.stack.embedded_broker", "--port", str(self.port)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        try:
            wait_listening(self.proc, self.host, self.port, timeout, "embedded broker")
        except BrokerError:
            self.stop()
            raise

    def stop(self) -> None:
        proc, self.proc = self.proc, None
        end_process(proc, signal.SIGTERM)


app = typer.Typer(add_completion=False)


@app.command()
def main(port: Annotated[int, typer.Option(help="TCP port on 127.0.0.1")] = 1883) -> None:
    """An MQTT 3.1.1 broker on loopback, without users or ACLs (demos only)."""
    asyncio.run(serve(port))


if __name__ == "__main__":
    app()
