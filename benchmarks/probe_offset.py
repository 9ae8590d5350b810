"""Clock-offset estimation: ours (weighted drift fit + stated bound) against NTP's simpler ones.

Simulated exchanges (the estimator is pure, so this measures the method, not the network):
a peer clock offset by 500 ms drifting at +50 ppm, pinged at 5 Hz for 120 s over one-way
delays drawn from the emulator's models. Errors are scored against the true offset from 10 s on.

    .venv/bin/python benchmarks/probe_offset.py
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable

import numpy as np

from services.latency_probe.netmodel import DelayModel, Normal, preset
from services.latency_probe.offset_estimator import NS_PER_S, Exchange, OffsetEstimator

MS = 1_000_000
T0 = 1_700_000_000 * NS_PER_S


def exchanges(
    up: DelayModel, down: DelayModel, offset_ms: float, drift_ppm: float, n: int, hz: float
) -> list[tuple[Exchange, float]]:
    out = []
    for k in range(n):
        t1 = T0 + int(k * NS_PER_S / hz)
        arrive = t1 + up.sample_ms() * MS
        true_at = lambda t: offset_ms * MS + drift_ppm * 1e-6 * (t - T0)  # noqa: E731
        t2 = int(arrive + true_at(arrive))
        t3 = t2 + 50_000
        t4 = int(arrive + 50_000 + down.sample_ms() * MS)
        out.append((Exchange(t1, t2, t3, t4), true_at(t4)))
    return out


Method = Callable[[Exchange], tuple[float, float]]  # → (offset estimate, stated bound) at t4


def ours() -> Method:
    est = OffsetEstimator(window=128)

    def step(ex: Exchange) -> tuple[float, float]:
        est.add(ex)
        e = est.estimate(ex.t4)
        assert e is not None
        return e.offset_ns, e.uncertainty_ns

    return step


def ntp_last() -> Method:
    def step(ex: Exchange) -> tuple[float, float]:
        return ex.offset_ns, ex.delay_ns / 2

    return step


def ntp_filter(n: int = 8, max_drift_ppm: float = 500.0) -> Method:
    """NTP's clock filter: of the last n exchanges, the one with the least delay."""
    win: deque[Exchange] = deque(maxlen=n)

    def step(ex: Exchange) -> tuple[float, float]:
        win.append(ex)
        best = min(win, key=lambda e: e.delay_ns)
        age = ex.t4 - best.mid_ns
        return best.offset_ns, best.delay_ns / 2 + max_drift_ppm * 1e-6 * age

    return step


def score(method: Method, data: list[tuple[Exchange, float]], hz: float) -> dict[str, float]:
    errs, bounds, covered = [], [], 0
    t_add = time.perf_counter()
    for k, (ex, truth) in enumerate(data):
        off, bound = method(ex)
        if k >= 10 * hz:
            err = abs(off - truth)
            errs.append(err / MS)
            bounds.append(bound / MS)
            covered += err <= bound
    cost_us = (time.perf_counter() - t_add) / len(data) * 1e6
    e = np.array(errs)
    return {
        "mean_err": float(e.mean()),
        "p99_err": float(np.percentile(e, 99)),
        "mean_bound": float(np.mean(bounds)),
        "coverage": covered / len(errs),
        "us_per_exchange": cost_us,
    }


def main() -> None:
    hz, n = 5.0, 600
    links: dict[str, tuple[DelayModel, DelayModel]] = {
        "edge preset both ways": (preset("edge", 1), preset("edge", 2)),
        "cloud preset both ways": (preset("cloud", 3), preset("cloud", 4)),
        "asymmetric 5 / 40 ms": (Normal(5, 1, seed=5), Normal(40, 4, seed=6)),
        "loopback-like 0.3 ms": (Normal(0.3, 0.1, seed=7), Normal(0.3, 0.1, seed=8)),
    }
    methods = {
        "ours (fit+bound)": ours,
        "NTP last exchange": ntp_last,
        "NTP min-delay of 8": ntp_filter,
    }
    print(f"offset 500 ms, drift +50 ppm, {hz:.0f} Hz pings, {n / hz:.0f} s;", end=" ")
    print("errors in ms from 10 s on\n")
    cols = ("mean|err|", "p99|err|", "mean bound", "covered", "µs/exch")
    print(f"{'link':24} {'method':20} " + " ".join(f"{c:>10}" for c in cols))
    for link, (up, down) in links.items():
        data = exchanges(up, down, 500.0, 50.0, n, hz)
        for name, make in methods.items():
            s = score(make(), data, hz)
            print(
                f"{link:24} {name:20} {s['mean_err']:10.3f} {s['p99_err']:10.3f} "
                f"{s['mean_bound']:10.3f} {s['coverage']:10.1%} {s['us_per_exchange']:10.1f}"
            )


def estimate_cost() -> None:
    """What the probe pays per glove sample: one estimate() of a full window."""
    est = OffsetEstimator(window=128)
    for ex, _ in exchanges(preset("edge", 1), preset("edge", 2), 500.0, 50.0, 128, 5.0):
        est.add(ex)
    t = T0 + 30 * NS_PER_S
    n = 20_000
    start = time.perf_counter()
    for k in range(n):
        est.estimate(t + k)
    us = (time.perf_counter() - start) / n * 1e6
    print(f"\nestimate() on a full 128-exchange window: {us:.1f} µs")


if __name__ == "__main__":
    main()
    estimate_cost()
