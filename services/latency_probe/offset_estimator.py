"""Clock offset, drift and a stated uncertainty from NTP-style four-timestamp exchanges.

A probe sends t1 (its clock), the peer stamps t2 on receipt and t3 on reply (the peer's
clock), the probe stamps t4 on the echo's arrival. With offset o = peer − local and the
one-way delays d↑, d↓ ≥ 0:

    t2 = t1 + d↑ + o      t4 = t3 + d↓ − o

so every exchange *proves* o ∈ [t3 − t4, t2 − t1] (width = the round-trip delay δ); its
midpoint θ is NTP's offset. The estimator fits o(t) = a + b·(t − t_ref) by weighted least
squares over a window of exchanges (the low-delay ones weigh most, as NTP's clock filter
prefers them), so b is the drift. The uncertainty it states at time t is

    u(t) = min_i [ δ_i/2 + |θ_i − ô(t_i)| + |t − t_i| · b_err ]

the hard bound of exchange i, plus how far the fit sits from that exchange's midpoint, plus
what the drift's error (3σ of the fitted slope, or a prior bound `max_drift_ppm` while the
fit cannot yet see the drift) can add since then. A clock step (a correction outside every
bound) restarts the window.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

NS_PER_S = 1_000_000_000


@dataclass(frozen=True)
class Exchange:
    """One ping/echo: t1, t4 on the local clock; t2, t3 on the peer's."""

    t1: int
    t2: int
    t3: int
    t4: int

    @property
    def delay_ns(self) -> int:
        """Round-trip network delay δ, the peer's turnaround removed."""
        return (self.t4 - self.t1) - (self.t3 - self.t2)

    @property
    def offset_ns(self) -> float:
        """NTP's offset θ: the midpoint of the proven interval."""
        return ((self.t2 - self.t1) + (self.t3 - self.t4)) / 2

    @property
    def mid_ns(self) -> float:
        """When (local clock) the exchange happened."""
        return (self.t1 + self.t4) / 2

    @property
    def bounds_ns(self) -> tuple[int, int]:
        """The interval the offset provably lies in (given one-way delays ≥ 0)."""
        return (self.t3 - self.t4, self.t2 - self.t1)

    def problem(self) -> str | None:
        """Why this exchange cannot be used, or None."""
        if self.t4 < self.t1:
            return "echo_before_ping"
        if self.t3 < self.t2:
            return "reply_before_receipt"
        if self.delay_ns < 0:
            return "negative_delay"
        return None


@dataclass(frozen=True)
class OffsetEstimate:
    """The offset of a peer's clock relative to ours, at local time `at_ns`."""

    at_ns: int
    offset_ns: float
    uncertainty_ns: float
    drift_ppm: float
    drift_uncertainty_ppm: float
    n: int
    rtt_min_ns: int
    rtt_median_ns: float

    def to_peer(self, local_ns: float) -> float:
        """A local time expressed on the peer's clock (using the offset at `at_ns`)."""
        return local_ns + self.offset_ns + self.drift_ppm * 1e-6 * (local_ns - self.at_ns)

    def offset_at(self, local_ns: float) -> float:
        return self.offset_ns + self.drift_ppm * 1e-6 * (local_ns - self.at_ns)


class OffsetEstimator:
    """Offset, drift and uncertainty of one peer's clock from a sliding window of exchanges."""

    def __init__(
        self,
        *,
        window: int = 64,
        max_drift_ppm: float = 500.0,
        min_fit_span_s: float = 2.0,
        step_threshold_ms: float = 50.0,
    ) -> None:
        if window < 4:
            raise ValueError("window must be at least 4 exchanges")
        self.window = window
        self.max_drift_ppm = max_drift_ppm
        self.min_fit_span_ns = min_fit_span_s * NS_PER_S
        self.step_threshold_ns = step_threshold_ms * 1e6
        # per exchange: time (ns after _origin, so floats keep ns precision), θ, δ
        self._tq: deque[float] = deque(maxlen=window)
        self._yq: deque[float] = deque(maxlen=window)
        self._dq: deque[float] = deque(maxlen=window)
        self._origin = 0
        self.rejected = 0
        self.steps = 0
        self._fit: tuple[float, float, float, float] | None = None  # a, b, b_err, t_ref
        self._t = np.zeros(0)
        self._base = np.zeros(0)
        self._rtt_min = 0
        self._rtt_median = 0.0

    def __len__(self) -> int:
        return len(self._tq)

    def add(self, ex: Exchange) -> str | None:
        """Take one exchange; returns why it was rejected, or None when used."""
        problem = ex.problem()
        if problem is not None:
            self.rejected += 1
            return problem
        if self._tq and self._is_step(ex):
            self.steps += 1
            self._tq.clear()
            self._yq.clear()
            self._dq.clear()
        if not self._tq:
            self._origin = ex.t1
        self._tq.append(((ex.t1 - self._origin) + (ex.t4 - self._origin)) / 2)
        self._yq.append(ex.offset_ns)
        self._dq.append(float(ex.delay_ns))
        n = len(self._tq)
        t = np.fromiter(self._tq, dtype=np.float64, count=n)
        y = np.fromiter(self._yq, dtype=np.float64, count=n)
        d = np.fromiter(self._dq, dtype=np.float64, count=n)
        self._fit = self._compute_fit(t, y, d)
        a, b, _, t_ref = self._fit
        # per exchange, δ/2 + |θ − fit|: what `estimate` needs besides the drift term
        self._t = t
        self._base = d / 2 + np.abs(y - (a + b * (t - t_ref)))
        self._rtt_min = int(np.min(d))
        ds = np.sort(d)  # np.median costs ~100 µs on 128 values; a sort a few
        self._rtt_median = float(ds[(n - 1) // 2] + ds[n // 2]) / 2
        return None

    def _is_step(self, ex: Exchange) -> bool:
        est = self.estimate(int(ex.mid_ns))
        if est is None:
            return False
        lo, hi = ex.bounds_ns
        margin = est.uncertainty_ns + self.step_threshold_ns
        return hi < est.offset_ns - margin or lo > est.offset_ns + margin

    def _compute_fit(
        self, t: npt.NDArray[np.float64], y: npt.NDArray[np.float64], d: npt.NDArray[np.float64]
    ) -> tuple[float, float, float, float]:
        t_ref = float(t[-1])
        # Low-delay exchanges bound the offset tightly; weigh them by 1/(δ/2)^2.
        half = np.maximum(d / 2, 1e3)  # at least 1 µs
        w = 1.0 / half**2
        sw = float(np.sum(w))
        prior = self.max_drift_ppm * 1e-6
        mean = float(np.sum(w * y) / sw)
        if len(t) < 8 or (t[-1] - t[0]) < self.min_fit_span_ns:
            return mean, 0.0, prior, t_ref
        x = (t - t_ref) / NS_PER_S  # seconds: well conditioned
        xm = float(np.sum(w * x) / sw)
        sxx = float(np.sum(w * (x - xm) ** 2))
        b_s = float(np.sum(w * (x - xm) * (y - mean)) / sxx)  # ns per second
        a = mean - b_s * xm
        resid = y - (a + b_s * x)
        # σ_b with the residuals' own scale (weights are relative), n − 2 degrees of freedom.
        s2 = float(np.sum(w * resid**2) / max(len(t) - 2, 1))
        sigma_b = float(np.sqrt(s2 / sxx)) / NS_PER_S  # ns per ns
        b = b_s / NS_PER_S
        b_err = max(3.0 * sigma_b, 1e-9)
        if b_err > prior or abs(b) > prior:
            # Too few or too noisy exchanges to see the drift: assume none, bounded by the prior.
            return mean, 0.0, prior, t_ref
        return a, b, b_err, t_ref

    def estimate(self, at_ns: int) -> OffsetEstimate | None:
        """The offset at local time `at_ns` with the bound it is stated to lie within."""
        fit = self._fit
        if not self._tq or fit is None:
            return None
        a, b, b_err, t_ref = fit
        at = float(at_ns - self._origin)
        bound = self._base + np.abs(at - self._t) * b_err
        return OffsetEstimate(
            at_ns=at_ns,
            offset_ns=a + b * (at - t_ref),
            uncertainty_ns=float(np.min(bound)),
            drift_ppm=b * 1e6,
            drift_uncertainty_ppm=b_err * 1e6,
            n=len(self._tq),
            rtt_min_ns=self._rtt_min,
            rtt_median_ns=self._rtt_median,
        )
