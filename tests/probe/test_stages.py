"""Stage arithmetic from hop stamps, clock correction, and the trajectory alignment."""

from __future__ import annotations

import numpy as np
import pytest

from services.latency_probe.alignment import best_lag
from services.latency_probe.stages import (
    ClockError,
    hop_stages,
    one_way_ms,
    stage_of,
    twin_update_ms,
)
from services.latency_probe.tracker import GloveTrack
from shared.schemas import Hop

MS = 1_000_000
T0 = 1_800_000_000_000_000_000


def by_stage(stages: list) -> dict[tuple[str, str], float]:  # type: ignore[type-arg]
    return {(d.stage, d.link): d.ms for d in stages}


def test_sample_stages_on_one_clock() -> None:
    hops = (Hop(service="glove_ingest", rx_ns=T0 + 3 * MS, tx_ns=T0 + 5 * MS),)
    stages = hop_stages(T0, hops, T0 + 26 * MS)
    got = by_stage(stages)
    assert got == {
        ("sensing", "glove_ingest"): pytest.approx(3.0),
        ("encoding", "glove_ingest"): pytest.approx(2.0),
        ("network", "glove_ingest>latency_probe"): pytest.approx(21.0),
    }
    net = one_way_ms(stages)
    assert net is not None and net.ms == pytest.approx(21.0)


def test_prediction_stages_skip_the_sample_hops_and_correct_clocks() -> None:
    # the edge host's clock runs 500 ms ahead of the probe's, known to ±0.4 ms
    edge = 500 * MS

    def clock_of(service: str) -> tuple[float, float]:
        return (edge, 0.4 * MS) if service == "glove_ingest" else (0.0, 0.0)

    hops = (
        Hop(service="glove_ingest", rx_ns=T0 + edge + 1 * MS, tx_ns=T0 + edge + 2 * MS),
        Hop(service="predictor-0of2", rx_ns=T0 + 22 * MS, tx_ns=T0 + 25 * MS),
    )
    stages = hop_stages(T0 + edge, hops, T0 + 26 * MS, clock_of=clock_of, skip_hops=1)
    assert by_stage(stages) == {
        ("network", "glove_ingest>predictor-0of2"): pytest.approx(20.0),
        ("prediction", "predictor-0of2"): pytest.approx(3.0),
        ("network", "predictor-0of2>latency_probe"): pytest.approx(1.0),
    }
    first = stages[0]
    assert first.uncertainty_ms == pytest.approx(0.4)
    # without the correction the same stamps would give a negative network delay
    with pytest.raises(ClockError):
        hop_stages(T0 + edge, hops, T0 + 26 * MS, skip_hops=1)


def test_negative_within_uncertainty_is_kept_beyond_it_is_refused() -> None:
    def clock_of(service: str) -> tuple[float, float]:
        return (0.0, 2.0 * MS) if service == "glove_ingest" else (0.0, 0.0)

    hops = (Hop(service="glove_ingest", rx_ns=T0, tx_ns=T0 + MS),)
    ok = hop_stages(T0, hops, T0 + MS - int(1.5 * MS), clock_of=clock_of)
    assert one_way_ms(ok).ms == pytest.approx(-1.5)  # type: ignore[union-attr]
    with pytest.raises(ClockError) as err:
        hop_stages(T0, hops, T0 - 5 * MS, clock_of=clock_of)
    assert err.value.delay.stage == "network"


def test_no_hops_is_one_network_stage_and_twin_update() -> None:
    stages = hop_stages(T0, (), T0 + 7 * MS)
    assert [(d.stage, round(d.ms, 3)) for d in stages] == [("network", 7.0)]
    tu = twin_update_ms(T0 + 9 * MS, T0 + 7 * MS)
    assert tu.stage == "twin_update" and tu.ms == pytest.approx(2.0)
    with pytest.raises(ClockError):  # the probe got the sample after the twin showed it
        twin_update_ms(T0 + 5 * MS, T0 + 7 * MS)
    assert stage_of("twin_state") == "twin_update"
    assert stage_of("predictor-1of4") == "prediction"
    assert stage_of("mystery") is None


def test_seq_tracking_counts_losses_and_lateness() -> None:
    tr = GloveTrack("g1")
    assert tr.seq(10) == ("first", 0)
    assert tr.seq(11) == ("ok", 0)
    assert tr.seq(15) == ("ok", 3)
    assert tr.seq(13) == ("out_of_order", 0)
    assert tr.seq(15) == ("duplicate", 0)
    assert tr.seq(0) == ("restart", 0)


def _trajectory(n: int = 400) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(n) * 20.0
    phase = t / 1000.0 * 2 * np.pi * 0.7
    vals = np.column_stack([20 + 15 * np.sin(phase + k) for k in range(7)])
    return t, vals


@pytest.mark.parametrize("lag", [-40.0, 0.0, 37.0, 120.0])
def test_alignment_finds_the_lag_of_a_delayed_copy(lag: float) -> None:
    t, vals = _trajectory()
    rng = np.random.default_rng(1)
    shown_t = t[50:350] + lag + rng.uniform(-1, 1, 300)  # what was at t is shown at t + lag
    shown_v = vals[50:350] + rng.normal(0, 0.3, (300, 7))
    al = best_lag(t, vals, shown_t, shown_v)
    assert al is not None
    assert al.lag_ms == pytest.approx(lag, abs=3.0)
    assert al.rmse_deg < 1.0
    if abs(lag) > 30:
        assert al.rmse_at_zero_deg > 3 * al.rmse_deg


def test_alignment_refuses_a_hand_that_does_not_move() -> None:
    t = np.arange(100) * 20.0
    still = np.full((100, 7), 10.0)
    assert best_lag(t, still, t + 5, still) is None


def test_alignment_compares_palm_angles_across_the_wrap() -> None:
    """A roll near ±180° shown as −179.9 for 180 is 0.1° off (the predictor wraps its roll;
    a replayed roll is clipped to ±180), and the truth is interpolated the short way."""
    t, vals = _trajectory()
    vals[:, 5] = 180.0 + 8.0 * np.sin(t / 1000.0 * 2 * np.pi * 0.7)
    truth = vals.copy()
    truth[:, 5] = (truth[:, 5] + 180.0) % 360.0 - 180.0  # wrapped, as a glove sends it
    shown_t = t[50:350] + 30.0
    shown_v = truth[50:350].copy()
    shown_v[:, 5] = np.where(shown_v[:, 5] > 0, shown_v[:, 5] - 360.0, shown_v[:, 5] + 360.0)
    al = best_lag(t, truth, shown_t, shown_v)
    assert al is not None and al.lag_ms == pytest.approx(30.0, abs=2.0)
    assert al.rmse_deg < 0.5
