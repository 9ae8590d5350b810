"""Online adaptation: on a signal whose dynamics the model never saw, the adapted model's
error falls below the frozen one's; memory stays bounded."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from services.predictor.engine import predict_deg
from services.predictor.model import PredictorModel
from services.predictor.online import OnlineAdapter, ReplayRing
from services.predictor.settings import PredictorSettings
from services.predictor.window import GloveWindow

AMP = 0.15


def changed_dynamics(model: PredictorModel, n: int) -> np.ndarray:
    """A hand that flutters: every joint alternates around a pose each sample (period 2),
    with an amplitude inside the model's correction bound. Hand data never does this."""
    assert model.residual is not None
    t = np.arange(n)
    norm = 0.5 + AMP * model.scale_for(1)[None, :] * np.where(t % 2 == 0, 1.0, -1.0)[:, None]
    return model.normalizer.inverse(norm)


def test_adapted_beats_frozen_on_changed_dynamics(tiny_model_path: Path) -> None:
    torch.manual_seed(0)  # the update noise: the same draws whatever ran before in the session
    adapted = PredictorModel.load(tiny_model_path)
    frozen = PredictorModel.load(tiny_model_path)
    settings = PredictorSettings(model=tiny_model_path, online=True, online_buffer=2000)
    online = OnlineAdapter(adapted, settings, "predictor-test")
    assert online.enabled
    k = 1
    signal = changed_dynamics(adapted, 2500)
    win = GloveWindow()
    errs_a, errs_f = [], []
    pending: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    for seq, hand in enumerate(signal):
        win.push(seq, seq, hand)
        online.observe("g", win)
        if seq in pending:
            pa, pf = pending.pop(seq)
            truth = adapted.normalizer.transform(hand)
            errs_a.append(float(np.mean((adapted.normalizer.transform(pa) - truth) ** 2)))
            errs_f.append(float(np.mean((frozen.normalizer.transform(pf) - truth) ** 2)))
        if not win.full:
            continue
        arr = win.array()[None]
        pending[seq + k] = (predict_deg(adapted, arr, k)[0], predict_deg(frozen, arr, k)[0])
        online.predicted(["g"], [win], k)
        if online.ring.size >= 128 and online._new >= 32:
            online.update_round(n_steps=8)
    assert online.ring.size <= 2000
    assert online.rounds > 20
    assert online.accepted > 0 and online.accepted + online.rejected == online.rounds
    early_f = float(np.mean(errs_f[-300:]))
    late_a = float(np.mean(errs_a[-300:]))
    print(f"online: frozen {early_f:.3g}, adapted {late_a:.3g} (last 300 predictions)")
    assert late_a < 0.5 * early_f, (late_a, early_f)


def test_replay_ring_is_bounded_and_overwrites_oldest() -> None:
    ring = ReplayRing(capacity=5, w=20)
    for i in range(12):
        ring.add(np.full((20, 7), i), 1, np.full(7, i))
    assert ring.size == 5
    assert sorted(ring.y[:, 0].tolist()) == [7.0, 8.0, 9.0, 10.0, 11.0]


def test_online_is_off_by_default(tiny_model_path: Path) -> None:
    assert PredictorSettings(model=tiny_model_path).online is False
