"""`python -m services.glove_ingest [--source serial --port /dev/pts/3 ...]`.

Settings come from `GREENTWIN_GLOVE_*` (and `GREENTWIN_MQTT_*` for the broker); flags of the
same names (`--source`, `--port`, `--replay_path`, `--gloves`, ...) override them.
"""

from __future__ import annotations

import sys

from services.glove_ingest.service import ConfigError, check
from services.glove_ingest.settings import GloveSettings
from shared.mqtt import Bus
from shared.runner import run_service, service_app


def start(settings: GloveSettings) -> int:
    try:
        check(settings)
    except ConfigError as exc:
        print(f"glove_ingest: {exc}", file=sys.stderr)
        return 2

    async def body(bus: Bus) -> None:
        from services.glove_ingest.service import run

        await run(bus, settings)

    return run_service("glove_ingest", settings, body)


app = service_app("glove_ingest", GloveSettings, start)

if __name__ == "__main__":
    app()
