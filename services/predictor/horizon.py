"""Horizon choice and sharding (pure logic)."""

from __future__ import annotations

import math
from collections.abc import Sequence

from services.predictor.data import SAMPLE_MS
from shared.partition import shard_of

__all__ = ["shard_of", "steps_for"]  # shard_of: one hash for every shard, in shared/


def steps_for(horizon_ms: float, supported: Sequence[int]) -> int:
    """A horizon in ms → whole 20 ms samples (half up), clamped to the supported ones."""
    k = math.floor(horizon_ms / SAMPLE_MS + 0.5)
    lo, hi = min(supported), max(supported)
    k = min(max(k, lo), hi)
    return min(supported, key=lambda h: (abs(h - k), h))
