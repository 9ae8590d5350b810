"""Replay of recorded takes (the data set's CSV format) as glove samples, at any speed."""

from __future__ import annotations

import asyncio
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from shared.handmath import PHI_MAX_DEG
from shared.recordings import Take
from shared.schemas import GloveSample, HandAngles, Hop, now_ns

SERVICE = "glove_ingest"
F64 = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Step:
    """One recorded row, its seq and when (ms after the replay started) it is due."""

    due_ms: float
    angles: tuple[float, ...]
    seq: int = 0


def as_glove(angles: npt.ArrayLike) -> F64:
    """A recorded row as the glove sends it: fingers within 0–45°, the palm's two tilts
    wrapped into (−180°, 180°] as atan2 gives them (the data set stores roll unwrapped within
    a take, up to several turns in a spin; clipping it would hold the hand at ±180°)."""
    a = np.array(angles, dtype=np.float64)
    a[..., :5] = np.clip(a[..., :5], 0.0, PHI_MAX_DEG)
    a[..., 5:] = 180.0 - np.mod(180.0 - a[..., 5:], 360.0)
    return a


def take_start_seqs(lengths: Sequence[int]) -> tuple[list[int], int]:
    """The seq of each take's first row, and the seqs one pass over the takes uses (a loop
    starts the next pass there). Takes are separate recordings, never one motion: between two
    takes one seq (and one period) is left out, so a consumer sees a gap there, as it would
    where the glove lost a sample, rather than the hand jumping in one sample."""
    starts = [sum(lengths[:i]) + i for i in range(len(lengths))]
    return starts, sum(lengths) + len(lengths)


def steps(takes: Sequence[Take], *, loop: bool, period_ms: float = 20.0) -> Iterator[Step]:
    """Takes one after another (see `take_start_seqs`: one seq and one period left out
    between two), forever when `loop`."""
    if not takes:
        raise ValueError("nothing to replay")
    base = 0.0
    seq = 0
    while True:
        for take in takes:
            rows = as_glove(take.angles)
            for t, row in zip(take.t_ms, rows, strict=True):
                yield Step(base + float(t), tuple(float(x) for x in row), seq)
                seq += 1
            base += float(take.t_ms[-1]) + 2 * period_ms
            seq += 1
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
