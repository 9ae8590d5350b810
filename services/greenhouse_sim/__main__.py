"""`python -m services.greenhouse_sim`: synthetic greenhouse telemetry for demos and tests."""

from __future__ import annotations

from services.greenhouse_sim.service import body
from services.greenhouse_sim.settings import GreenhouseSimSettings
from shared.mqtt import Bus
from shared.runner import run_service, service_app


def start(settings: GreenhouseSimSettings) -> int:
    async def run(bus: Bus) -> None:
        await body(bus, settings)

    return run_service("greenhouse_sim", settings, run)


app = service_app("greenhouse_sim", GreenhouseSimSettings, start)

if __name__ == "__main__":
    app()
