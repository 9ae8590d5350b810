"""The one way a service process starts: logging, the bus, its loops in one TaskGroup.

`python -m services.<name>` builds its settings and calls `run_service`, which owns the
broker connection (`async with`-style, for the whole process) and hands it to the service's
body. A refused login exits with status 2 and a clear message instead of retrying.
"""

from __future__ import annotations

import asyncio
import logging
import signal
import sys
from collections.abc import Callable, Coroutine
from typing import Any

from prometheus_client import start_http_server

from shared.errors import AuthRefused
from shared.logs import event, setup_logging
from shared.mqtt import Bus
from shared.settings import BusSettings, ServiceSettings

log = logging.getLogger("greentwin.runner")
Body = Callable[[Bus], Coroutine[Any, Any, None]]


def make_bus(service: str, bus: BusSettings, settings: ServiceSettings, version: str = "") -> Bus:
    return Bus(
        service,
        bus,
        username=settings.mqtt_username,
        password=settings.mqtt_password.get_secret_value() if settings.mqtt_password else None,
        client_id=settings.client_id,
        instance=settings.instance,
        version=version,
    )


async def serve(bus: Bus, body: Body) -> None:
    """Run the service's body inside the bus session until either ends."""
    async with bus:
        await body(bus)


def run_service(
    service: str, settings: ServiceSettings, body: Body, bus_settings: BusSettings | None = None
) -> int:
    """Entry point for `__main__`: returns the process exit status."""
    setup_logging(service, settings.log_level, settings.log_format)
    bus = make_bus(service, bus_settings or BusSettings(), settings)
    if settings.metrics_port:
        start_http_server(settings.metrics_port, addr=settings.metrics_host)
        event(log, logging.INFO, "metrics_listening", port=settings.metrics_port)

    async def main() -> None:
        task = asyncio.current_task()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            if task is not None:
                loop.add_signal_handler(sig, task.cancel)
        try:
            await serve(bus, body)
        except asyncio.CancelledError:
            event(log, logging.INFO, "stopped", service=service)

    refused: list[BaseException] = []
    try:
        asyncio.run(main())
    except* AuthRefused as group:
        refused.extend(group.exceptions)
    if refused:
        print(
            f"{service}: {refused[0]} (check GREENTWIN_*_MQTT_USERNAME/PASSWORD)", file=sys.stderr
        )
        return 2
    return 0
