"""The clock-offset estimator against a simulated peer whose clock is offset and drifting."""

from __future__ import annotations

import numpy as np
import pytest

from services.latency_probe.offset_estimator import NS_PER_S, Exchange, OffsetEstimator

MS = 1_000_000


class Peer:
    """o(t) = offset + drift·(t − t0), with asymmetric, jittery one-way delays."""

    def __init__(self, offset_ms: float, drift_ppm: float, up_ms: float, down_ms: float) -> None:
        self.o0 = offset_ms * MS
        self.b = drift_ppm * 1e-6
        self.t0 = 1_700_000_000 * NS_PER_S
        self.up, self.down = up_ms, down_ms
        self.rng = np.random.default_rng(7)

    def offset(self, t: float) -> float:
        return self.o0 + self.b * (t - self.t0)

    def exchange(self, t1: int) -> Exchange:
        d_up = self.rng.exponential(self.up) * MS + 0.2 * MS
        d_down = self.rng.exponential(self.down) * MS + 0.2 * MS
        arrive = t1 + d_up
        t2 = int(arrive + self.offset(arrive))
        t3 = t2 + 50_000  # 50 µs turnaround on the peer
        leave = arrive + 50_000
        t4 = int(leave + d_down)
        return Exchange(t1, t2, t3, t4)


@pytest.mark.parametrize(
    ("offset_ms", "drift_ppm", "up_ms", "down_ms"),
    [(250.0, 0.0, 2.0, 2.0), (-1234.5, 80.0, 1.0, 15.0), (40_000.0, -300.0, 20.0, 20.0)],
)
def test_recovers_offset_and_drift_within_its_stated_bound(
    offset_ms: float, drift_ppm: float, up_ms: float, down_ms: float
) -> None:
    peer = Peer(offset_ms, drift_ppm, up_ms, down_ms)
    est = OffsetEstimator(window=128)
    t = peer.t0
    misses = 0
    for _ in range(240):  # two minutes at one exchange per 0.5 s
        ex = peer.exchange(t)
        assert est.add(ex) is None
        at = ex.t4
        e = est.estimate(at)
        assert e is not None
        if abs(e.offset_ns - peer.offset(at)) > e.uncertainty_ns:
            misses += 1
        # the bound also holds a while ahead (drift error grows it)
        later = at + 3 * NS_PER_S
        if (
            abs(est.estimate(later).offset_ns - peer.offset(later))
            > est.estimate(later).uncertainty_ns
        ):  # type: ignore[union-attr]
            misses += 1
        t += NS_PER_S // 2
    assert misses == 0
    final = est.estimate(t)
    assert final is not None
    # The bound is useful, not just true: tighter than half a typical round trip.
    assert final.uncertainty_ns < final.rtt_median_ns / 2
    assert abs(final.offset_ns - peer.offset(t)) < final.uncertainty_ns
    if drift_ppm:
        # drift seen, within its stated 3σ, and the fit is no longer the 500 ppm prior
        assert final.drift_uncertainty_ppm < 500.0
        assert abs(final.drift_ppm - drift_ppm) <= final.drift_uncertainty_ppm


def test_before_a_fit_the_bound_uses_the_prior_drift() -> None:
    peer = Peer(100.0, 0.0, 1.0, 1.0)
    est = OffsetEstimator(window=16, max_drift_ppm=500.0)
    ex = peer.exchange(peer.t0)
    est.add(ex)
    e_now = est.estimate(ex.t4)
    e_later = est.estimate(ex.t4 + 10 * NS_PER_S)
    assert e_now is not None and e_later is not None
    assert e_now.uncertainty_ns <= ex.delay_ns / 2 + 1_000  # + drift prior over half an RTT
    # 10 s at 500 ppm may add 5 ms
    assert e_later.uncertainty_ns == pytest.approx(e_now.uncertainty_ns + 5 * MS, rel=0.01)


def test_impossible_exchanges_are_rejected_and_not_used() -> None:
    est = OffsetEstimator()
    assert est.add(Exchange(100, 50, 60, 90)) == "echo_before_ping"
    assert est.add(Exchange(100, 50, 40, 200)) == "reply_before_receipt"
    assert est.add(Exchange(100, 1000, 1500, 200)) == "negative_delay"
    assert est.rejected == 3
    assert len(est) == 0
    assert est.estimate(0) is None


def test_a_clock_step_restarts_the_window() -> None:
    peer = Peer(10.0, 0.0, 1.0, 1.0)
    est = OffsetEstimator(window=32)
    t = peer.t0
    for _ in range(20):
        est.add(peer.exchange(t))
        t += NS_PER_S // 2
    peer.o0 += 2_000 * MS  # the peer's NTP daemon stepped its clock by 2 s
    est.add(peer.exchange(t))
    assert est.steps == 1
    assert len(est) == 1
    e = est.estimate(t)
    assert e is not None
    assert abs(e.offset_ns - peer.offset(t)) <= e.uncertainty_ns


def test_exchange_arithmetic() -> None:
    # offset +1000, up 10, down 30, turnaround 5 (all ns)
    ex = Exchange(t1=0, t2=1010, t3=1015, t4=45)
    assert ex.delay_ns == 40
    assert ex.offset_ns == (1010 + 970) / 2
    lo, hi = ex.bounds_ns
    assert lo <= 1000 <= hi
    assert hi - lo == ex.delay_ns
