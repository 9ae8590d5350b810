"""Replay of recorded takes (the data set's CSV format) as glove samples, at any speed."""

from __future__ import annotations

import asyncio
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from shared.handmath import PHI_MAX_DEG
from shared.recordings import Take
from shared.schemas import GloveSample, HandAngles, Hop, now_ns

SERVICE = "glove_ingest"


@dataclass(frozen=True)
class Step:
    """One recorded row and when (ms after the replay started) it is due."""

    due_ms: float
    angles: tuple[float, ...]


def steps(takes: Sequence[Take], *, loop: bool, period_ms: float = 20.0) -> Iterator[Step]:
    """Takes back to back (one period apart), forever when `loop`."""
    if not takes:
        raise ValueError("nothing to replay")
    base = 0.0
    while True:
        for take in takes:
            fingers = np.clip(take.angles[:, :5], 0.0, PHI_MAX_DEG)
            tilt = np.clip(take.angles[:, 5:], -180.0, 180.0)
            rows = np.hstack([fingers, tilt])
            for t, row in zip(take.t_ms, rows, strict=True):
                yield Step(base + float(t), tuple(float(x) for x in row))
            base += float(take.t_ms[-1]) + period_ms
        if not loop:
            return


def sample_of(
    glove: str,
    seq: int,
    t_sense_ns: int,
    angles: Sequence[float],
    rx_ns: int,
    user: str | None = None,
) -> GloveSample:
    """A replayed row; `user` names whose hand it is, so a per-user model can be picked."""
    return GloveSample(
        glove=glove,
        seq=seq,
        t_sense_ns=t_sense_ns,
        hand=HandAngles.from_array(angles),
        user=user,
        source="replay",
        hops=(Hop(service=SERVICE, rx_ns=rx_ns, tx_ns=now_ns()),),
    )


async def sleep_until(loop: asyncio.AbstractEventLoop, when: float) -> None:
    delay = when - loop.time()
    if delay > 0:
        await asyncio.sleep(delay)
