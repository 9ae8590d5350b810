"""`python -m services.latency_probe`: the probe as a service."""

from __future__ import annotations

from services.latency_probe.service import run
from services.latency_probe.settings import ProbeSettings
from shared.mqtt import Bus
from shared.runner import run_service, service_app


def start(settings: ProbeSettings) -> int:
    async def body(bus: Bus) -> None:
        await run(bus, settings)

    return run_service("latency_probe", settings, body)


app = service_app("latency_probe", ProbeSettings, start)

if __name__ == "__main__":
    app()
