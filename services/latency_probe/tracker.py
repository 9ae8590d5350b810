"""Per-glove bookkeeping of the probe: seq gaps, latency window, true and shown trajectories."""

from __future__ import annotations

from collections import OrderedDict, deque
from dataclasses import dataclass, field
from typing import Literal, NamedTuple

import numpy as np

from services.latency_probe.alignment import Alignment, best_lag

SeqEvent = Literal["ok", "first", "duplicate", "out_of_order", "restart"]
RESTART_GAP = 10_000  # a jump back this far is a restarted sender, not a late message


class Receipt(NamedTuple):
    rx_ns: int
    sent_ns: int | None
    waited_ms: float


@dataclass
class GloveTrack:
    glove: str
    window: int = 500
    last_seq: int | None = None
    horizon_ms: float | None = None
    shown_source: Literal["twin", "prediction"] | None = None
    one_way_ms: deque[float] = field(default_factory=deque)
    true_t: deque[float] = field(default_factory=deque)
    true_v: deque[tuple[float, ...]] = field(default_factory=deque)
    shown_t: deque[float] = field(default_factory=deque)
    shown_v: deque[tuple[float, ...]] = field(default_factory=deque)
    # seq → the probe's receipt of that sample: (rx_ns, sent_ns, waited_ms): its receipt, its
    # last hop's publish on the probe's clock (None without hops), and how much of the time
    # between the two the probe's own loop was stalled (starvation.py)
    sample_rx: OrderedDict[int, Receipt] = field(default_factory=OrderedDict)
    twin_real_seq: int | None = None
    aligned: Alignment | None = None  # the latest measured lag (recomputed every few s)

    def seq(self, seq: int) -> tuple[SeqEvent, int]:
        """Classify a new seq; the second value is how many were lost before it."""
        last = self.last_seq
        if last is None:
            self.last_seq = seq
            return "first", 0
        if seq == last:
            return "duplicate", 0
        if seq < last:
            if last - seq > RESTART_GAP or seq == 0:
                self.last_seq = seq
                return "restart", 0
            return "out_of_order", 0
        self.last_seq = seq
        return "ok", seq - last - 1

    def add_latency(self, ms: float) -> None:
        self._push(self.one_way_ms, ms)

    def add_true(self, t_ms: float, values: tuple[float, ...]) -> None:
        self._push(self.true_t, t_ms)
        self._push(self.true_v, values)

    def add_shown(self, t_ms: float, values: tuple[float, ...]) -> None:
        self._push(self.shown_t, t_ms)
        self._push(self.shown_v, values)

    def remember_rx(
        self, seq: int, rx_ns: int, sent_ns: int | None = None, waited_ms: float = 0.0
    ) -> None:
        self.sample_rx[seq] = Receipt(rx_ns, sent_ns, waited_ms)
        while len(self.sample_rx) > 512:
            self.sample_rx.popitem(last=False)

    def _push(self, q: deque[float] | deque[tuple[float, ...]], value: object) -> None:
        q.append(value)  # type: ignore[arg-type]
        while len(q) > self.window:
            q.popleft()

    def one_way_summary(self) -> tuple[float, float, int] | None:
        """Median and p99 of the window's one-way latency, and how many samples.

        The median, not the mean: the predictor sizes its horizon on it, and one stall of a
        few hundred ms would drag a 10 s mean up by tens of ms, making the twin run ahead of
        the hand for the whole window (seen in the edge experiment; docs/probe.md).
        """
        if not self.one_way_ms:
            return None
        arr = np.fromiter(self.one_way_ms, dtype=np.float64)
        return float(np.median(arr)), float(np.percentile(arr, 99)), len(arr)

    def alignment(self) -> Alignment | None:
        if len(self.shown_t) < 20 or len(self.true_t) < 20:
            return None
        return best_lag(
            np.fromiter(self.true_t, dtype=np.float64),
            np.array(self.true_v, dtype=np.float64),
            np.fromiter(self.shown_t, dtype=np.float64),
            np.array(self.shown_v, dtype=np.float64),
            lags_ms=np.arange(-150.0, 251.0, 1.0),
        )
