"""The probe's own lateness: when its event loop did not run, from a heartbeat (pure).

The probe is an observer on the same CPUs as the services it measures. When it is the starved
process (its loop stalled, or busy with a backlog of messages), its receipt time of a message
is late by its own wait, not by the network's: the last network stage (`… > latency_probe`)
grows, and the twin's update delay, which takes the probe's receipt of a sample as the twin's
(the twin publishes no hop), comes out too small or negative.

A heartbeat task sleeps `tick_ms` and notes how late it woke (`tick`); a wake-up later than
`stall_ms` after it was due marks the interval between as a stall of the probe's loop. A stall
still in progress (the heartbeat is overdue at the moment a handler runs) counts too: a backlog
of messages keeps the heartbeat from running. `waited_ms(since, rx)` is how much of the
interval a message spent between its sender's stamp and the probe's receipt lies in stalls:
the part of that stage that is the probe's own wait.

All times are the probe's clock in ns (the same clock as its receipt stamps).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass


@dataclass(frozen=True)
class Stall:
    start_ns: int
    end_ns: int

    @property
    def ms(self) -> float:
        return (self.end_ns - self.start_ns) / 1e6


class LoopWatch:
    """Recent stalls of the probe's event loop, bounded (`keep` of them, `horizon_ms` back)."""

    def __init__(
        self,
        *,
        tick_ms: float = 10.0,
        stall_ms: float = 5.0,
        keep: int = 256,
        horizon_ms: float = 10_000.0,
    ) -> None:
        if tick_ms <= 0 or stall_ms < 0 or keep < 1:
            raise ValueError("tick_ms > 0, stall_ms >= 0, keep >= 1")
        self.tick_ns = int(tick_ms * 1e6)
        self.stall_ns = int(stall_ms * 1e6)
        self.horizon_ns = int(horizon_ms * 1e6)
        self.stalls: deque[Stall] = deque(maxlen=keep)
        self.due_ns: int | None = None  # when the heartbeat should next run
        self.max_lag_ms = 0.0  # the longest stall seen (for the log line)

    def start(self, now_ns: int) -> None:
        self.due_ns = now_ns + self.tick_ns

    def tick(self, now_ns: int) -> float:
        """The heartbeat woke at `now_ns`: its lateness in ms (a stall if over `stall_ms`)."""
        if self.due_ns is None:
            self.start(now_ns)
            return 0.0
        lag_ns = now_ns - self.due_ns
        if lag_ns > self.stall_ns:
            self.stalls.append(Stall(self.due_ns, now_ns))
            self.max_lag_ms = max(self.max_lag_ms, lag_ns / 1e6)
        self.due_ns = now_ns + self.tick_ns
        while self.stalls and now_ns - self.stalls[0].end_ns > self.horizon_ns:
            self.stalls.popleft()
        return max(lag_ns, 0) / 1e6

    def ongoing_ms(self, now_ns: int) -> float:
        """How long the heartbeat is overdue now (0 unless over `stall_ms`)."""
        if self.due_ns is None:
            return 0.0
        lag_ns = now_ns - self.due_ns
        return lag_ns / 1e6 if lag_ns > self.stall_ns else 0.0

    def waited_ms(self, since_ns: int, rx_ns: int) -> float:
        """How much of [since_ns, rx_ns] the probe's loop was stalled (ms, ≥ 0)."""
        if rx_ns <= since_ns:
            return 0.0
        total = 0
        intervals = list(self.stalls)
        if self.due_ns is not None and rx_ns - self.due_ns > self.stall_ns:
            intervals.append(Stall(self.due_ns, rx_ns))
        for s in intervals:
            lo, hi = max(s.start_ns, since_ns), min(s.end_ns, rx_ns)
            if hi > lo:
                total += hi - lo
        return total / 1e6
