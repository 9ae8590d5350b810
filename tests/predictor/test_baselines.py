"""Each baseline on a signal with a known answer."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from services.predictor.baselines import ConstantVelocity, Hold, Kalman, Linear, kalman_cv
from services.predictor.data import Windows

F64 = npt.NDArray[np.float64]


def windows_of(signal: F64, k: int, w: int = 20) -> Windows:
    """Windows of a (T, 7) signal with targets k steps after the newest sample."""
    idx = np.arange(w - 1, len(signal) - k)
    x = np.stack([signal[i - w + 1 : i + 1] for i in idx]).astype(np.float32)
    y = signal[idx + k].astype(np.float32)
    return Windows(x, y, np.zeros(len(idx), np.int64), ("u",) * len(idx))


def ramp(n: int = 200) -> F64:
    t = np.arange(n)[:, None]
    return np.asarray(0.1 + 0.002 * t * np.arange(1, 8)[None, :], np.float64)


def sines(n: int = 400, seed: int = 0) -> F64:
    """The same seven frequencies every time; the phases depend on the seed."""
    rng = np.random.default_rng(seed)
    t = np.arange(n)[:, None]
    freq = np.linspace(0.05, 0.2, 7)
    phase = rng.uniform(0, 2 * np.pi, size=7)
    return 0.5 + 0.3 * np.sin(freq * t + phase)


def test_hold_repeats_the_last_sample() -> None:
    w = windows_of(ramp(), 3)
    assert np.allclose(Hold().predict(w.x, 3), w.x[:, -1, :])


def test_constant_velocity_is_exact_on_a_ramp() -> None:
    w = windows_of(ramp(), 4)
    assert np.allclose(ConstantVelocity().predict(w.x, 4), w.y, atol=1e-5)
    assert not np.allclose(Hold().predict(w.x, 4), w.y, atol=1e-3)


def test_kalman_tracks_a_ramp_and_is_tuned_on_training_windows() -> None:
    w = windows_of(ramp(), 2)
    out = kalman_cv(w.x, 2, np.full(7, 1e-4))
    assert np.allclose(out, w.y, atol=2e-3)
    k = Kalman()
    train = windows_of(sines(seed=1), 2)
    k.fit({2: train}, {})
    assert k.ratio[2].shape == (7,)
    test = windows_of(sines(seed=2), 2)
    err_k = np.mean((k.predict(test.x, 2) - test.y) ** 2)
    err_hold = np.mean((Hold().predict(test.x, 2) - test.y) ** 2)
    assert err_k < 0.5 * err_hold


def test_linear_learns_a_sinusoid_exactly() -> None:
    # x[t+1] = 2cos(ω)x[t] − x[t−1] (+ offset): a window predictor can be exact.
    for k in (1, 5):
        train = windows_of(sines(seed=3), k)
        val = windows_of(sines(seed=4), k)
        lin = Linear()
        lin.fit({k: train}, {k: val})
        test = windows_of(sines(seed=5), k)
        err = np.mean((lin.predict(test.x, k) - test.y) ** 2)
        hold = np.mean((test.x[:, -1, :] - test.y) ** 2)
        assert err < 1e-3 * hold, (k, err, hold)
        assert lin.form[k] in ("joint", "cross")
