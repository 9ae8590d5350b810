"""`python -m services.predictor [--shard i/n] [--model FILE] [--horizon-ms H] [--online]`.

Settings come from `GREENTWIN_MQTT_*` and `GREENTWIN_PREDICTOR_*`; flags override them. With
n > 1 shards the MQTT client id (and status topic) defaults to `predictor-<i>of<n>`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from services.predictor.settings import PredictorSettings, parse_shard
from shared.mqtt import Bus
from shared.runner import run_service


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m services.predictor")
    ap.add_argument("--shard", help="i/n: serve the gloves whose hash % n == i")
    ap.add_argument("--model", type=Path, help="default model file")
    ap.add_argument("--models-dir", type=Path, help="folder of per-user models <user>.pt")
    ap.add_argument("--horizon-ms", type=float, help="fixed horizon (default: from the probe)")
    ap.add_argument("--online", action="store_true", help="adapt the model online")
    args = ap.parse_args(argv)
    overrides: dict[str, object] = {}
    if args.shard:
        try:
            parse_shard(args.shard)
        except ValueError as exc:
            ap.error(str(exc))
        overrides["shard"] = args.shard
    for key in ("model", "models_dir", "horizon_ms"):
        if getattr(args, key) is not None:
            overrides[key] = getattr(args, key)
    if args.online:
        overrides["online"] = True
    settings = PredictorSettings(**overrides)  # type: ignore[arg-type]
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


if __name__ == "__main__":
    sys.exit(main())
