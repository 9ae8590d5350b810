"""Run one greentwin service under cProfile and write its profile when it stops (SIGTERM):

    python benchmarks/profile_service.py services.predictor OUT.prof [service flags]

`benchmarks/throughput.py … --profile DIR` starts the services this way; read the profiles
with `python -m pstats OUT.prof` (sort cumulative, stats 30). cProfile slows the process
about twofold; the shares, not the absolute times, are what it tells.
"""

from __future__ import annotations

import cProfile
import importlib
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

SETTINGS = {
    "services.predictor": ("services.predictor.settings", "PredictorSettings"),
    "services.twin_state": ("services.twin_state.settings", "TwinSettings"),
    "services.glove_ingest": ("services.glove_ingest.settings", "GloveSettings"),
    "services.latency_probe": ("services.latency_probe.settings", "ProbeSettings"),
    "services.arm_commander": ("services.arm_commander.settings", "ArmSettings"),
}


def main() -> None:
    module, out = sys.argv[1], sys.argv[2]
    entry = importlib.import_module(module + ".__main__")
    settings_module, cls = SETTINGS[module]
    settings = getattr(importlib.import_module(settings_module), cls)()
    if module == "services.predictor" and "--shard" in sys.argv:
        shard = sys.argv[sys.argv.index("--shard") + 1]
        settings = settings.model_copy(update={"shard": shard})
    profile = cProfile.Profile()
    profile.enable()
    try:
        entry.start(settings)
    finally:
        profile.disable()
        profile.dump_stats(out)


if __name__ == "__main__":
    main()
