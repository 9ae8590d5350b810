"""The selector: scored in hindsight, it follows whichever candidate the motion favours."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import numpy.typing as npt

from services.predictor.data import load_takes
from services.predictor.model import PredictorModel
from services.predictor.selector import Selector, bank_for_model
from services.predictor.served import replay_take
from tests.predictor.conftest import FIXTURE

F64 = npt.NDArray[np.float64]


def smooth_ramp(n: int = 150) -> F64:
    """Every joint moving at a constant rate inside its range: constant velocity is exact."""
    t = np.arange(n)[:, None] / n
    lo = np.array([5.0, 5.0, 5.0, 5.0, 5.0, -40.0, -30.0])
    hi = np.array([40.0, 35.0, 30.0, 40.0, 35.0, 40.0, 30.0])
    out: F64 = lo + (hi - lo) * t
    return out


def test_never_worse_than_its_best_candidate_on_a_toy() -> None:
    sel = Selector(("a", "b"), halflife=5.0)
    truth = np.zeros(7)
    for seq in range(40):
        sel.observe("g", seq, truth)
        name, _ = sel.serve("g", seq, 1, np.stack([np.full(7, 0.5), np.full(7, 0.01)]))
    assert name == "b" and sel.choose("g", 1) == 1
    sel.observe("g", 40, truth)
    assert sel.recent_error("g", 1)[1] < 1e-3


def test_switches_to_constant_velocity_on_a_ramp_and_back_on_the_glove(
    tiny_model_path: Path,
) -> None:
    model = PredictorModel.load(tiny_model_path)
    bank = bank_for_model(model)
    sel = Selector(bank.names)
    glove = load_takes([FIXTURE], "dynamic")
    k = 1

    def chosen() -> str:
        return bank.names[sel.choose("g", k)]

    def play(takes: list[F64]) -> list[str]:
        served: list[str] = []
        for a in takes:
            served += replay_take(sel, bank, model.normalizer, "g", a, k)[1]
        return served

    play(list(glove.angles[:5]))
    assert chosen() == "learned"
    served = play([smooth_ramp()])
    assert chosen() == "constant_velocity"
    assert served[-1] == "constant_velocity"  # exact on a ramp: nothing else is blended in
    play(list(glove.angles[5:]))
    assert chosen() == "learned"


def test_the_served_kalman_is_the_filter_itself() -> None:
    from services.predictor.baselines import kalman_cv
    from services.predictor.selector import KALMAN_RATIO, _kalman

    x = np.random.default_rng(0).normal(size=(50, 20, 7)).cumsum(axis=1)
    for k in (1, 5):
        assert np.allclose(_kalman(x, k), kalman_cv(x, k, np.full(7, KALMAN_RATIO)), atol=1e-9)
