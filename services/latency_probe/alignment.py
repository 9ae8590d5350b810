"""The lag that best aligns the twin's displayed trajectory with the true one (pure numpy).

The true hand is the glove's samples at their sensing time; the displayed hand is what the
twin showed (a real sample or a prediction) at the moment it showed it. If the twin trails
the hand by L ms, what it shows at τ is the true hand at τ − L. We search L over a grid and
keep the one with the least mean squared error; the error left there says how faithful the
shown motion is once its delay is taken out. L < 0: the twin shows the hand ahead of time.

Angles that wrap (the palm's roll and pitch, `periodic` columns) are interpolated unwrapped
and compared as the smallest angle between them: a prediction of −179.9° for a hand at 180°
is 0.1° off, not 359.9°.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]
PALM = (5, 6)  # palm_x, palm_y in the seven angles (shared.schemas.JOINTS)


@dataclass(frozen=True)
class Alignment:
    lag_ms: float
    rmse_deg: float  # after alignment, over all joints
    rmse_at_zero_deg: float  # with no lag taken out
    n: int


def best_lag(
    true_t_ms: Array,
    true_values: Array,
    shown_t_ms: Array,
    shown_values: Array,
    *,
    lags_ms: Array | None = None,
    min_points: int = 20,
    min_motion_deg: float = 0.5,
    periodic: Sequence[int] = PALM,
) -> Alignment | None:
    """None when there is too little overlap, or the hand hardly moved (no lag to see)."""
    tt = np.asarray(true_t_ms, dtype=np.float64)
    tv = np.asarray(true_values, dtype=np.float64)
    st = np.asarray(shown_t_ms, dtype=np.float64)
    sv = np.asarray(shown_values, dtype=np.float64)
    if len(tt) < 2 or len(st) < min_points:
        return None
    order = np.argsort(tt, kind="stable")
    tt, tv = tt[order], tv[order].copy()
    wrap = [j for j in periodic if j < tv.shape[1]]
    if wrap:
        tv[:, wrap] = np.unwrap(tv[:, wrap], period=360.0, axis=0)
    if float(np.max(np.std(tv, axis=0))) < min_motion_deg:
        return None
    grid = np.arange(-200.0, 301.0, 1.0) if lags_ms is None else np.asarray(lags_ms, float)
    dims = tv.shape[1]

    def mse(lags: Array) -> tuple[Array, npt.NDArray[np.int64]]:
        """Mean squared error at each lag, all lags at once (one interp per joint)."""
        q = st[None, :] - lags[:, None]
        ok = (q >= tt[0]) & (q <= tt[-1])
        err = np.zeros(q.shape)
        for j in range(dims):
            ref = np.interp(q.ravel(), tt, tv[:, j]).reshape(q.shape)
            d = sv[None, :, j] - ref
            if j in wrap:
                d = (d + 180.0) % 360.0 - 180.0
            err += d**2
        n = ok.sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            out = (err * ok).sum(axis=1) / (n * dims)
        out[n < min_points] = np.inf
        return out, n

    # coarse (every 5th lag), then every lag around the coarse minimum
    coarse = grid[::5]
    values, _ = mse(coarse)
    if not np.isfinite(values).any():
        return None
    centre = float(coarse[int(np.argmin(values))])
    fine = grid[np.abs(grid - centre) <= 5.0 * max(float(np.median(np.diff(grid))), 1e-9)]
    values, counts = mse(fine)
    i = int(np.argmin(values))
    zero, _ = mse(np.array([0.0]))
    return Alignment(
        lag_ms=float(fine[i]),
        rmse_deg=float(np.sqrt(values[i])),
        rmse_at_zero_deg=float(np.sqrt(zero[0])) if np.isfinite(zero[0]) else float("nan"),
        n=int(counts[i]),
    )
