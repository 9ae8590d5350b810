"""`python -m services.predictor [--shard i/n] [--model FILE] [--horizon-ms H] [--online]`.

Settings come from `GREENTWIN_MQTT_*` and `GREENTWIN_PREDICTOR_*`; flags override them. With
n > 1 shards the MQTT client id (and status topic) defaults to `predictor-<i>of<n>`.
"""

from __future__ import annotations

import sys

from services.predictor.settings import PredictorSettings
from shared.mqtt import Bus
from shared.runner import run_service, service_app


def start(settings: PredictorSettings) -> int:
    i, n = settings.shard_pair()
    if n > 1 and settings.instance == "main":
        settings = settings.model_copy(update={"instance": f"{i}of{n}"})
    if not settings.model.is_file():
        print(f"predictor: no model file at {settings.model}", file=sys.stderr)
        return 2

    async def body(bus: Bus) -> None:
        import torch

        from services.predictor.service import run

        torch.set_num_threads(1)
        await run(bus, settings)

    return run_service("predictor", settings, body)


app = service_app("predictor", PredictorSettings, start)

if __name__ == "__main__":
    app()
