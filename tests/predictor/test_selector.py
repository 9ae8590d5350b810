"""The selector: scored in hindsight, it follows whichever candidate the motion favours."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest

from services.predictor.data import load_takes, window_positions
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
    glove = load_takes([FIXTURE], "dynamic")
    k = 1
    for per_joint in (False, True):
        sel = Selector(bank.names, per_joint=per_joint)

        def chosen(sel: Selector = sel) -> str:
            return bank.names[sel.choose("g", k)]

        def play(takes: list[F64], sel: Selector = sel) -> tuple[list[str], F64]:
            served: list[str] = []
            hands = []
            for a in takes:
                out, names = replay_take(sel, bank, model.normalizer, "g", a, k)
                served += names
                hands.append(out)
            return served, np.concatenate(hands)

        play(list(glove.angles[:5]))
        assert chosen() == "learned"
        ramp = smooth_ramp()
        served, hands = play([ramp])
        truth = model.normalizer.transform(ramp)[window_positions(len(ramp), k) + k]
        err = np.abs(hands - truth)[-20:]
        if not per_joint:
            assert chosen() == "constant_velocity"
            assert served[-1] == "constant_velocity"  # exact on a ramp: nothing blended in
        else:
            # most joints by a candidate exact on a ramp (constant velocity or the Kalman
            # filter: whichever the glove's takes left the lower recent error on the joint)
            assert chosen() in {"constant_velocity", "kalman"}, sel.choice("g", k)
        # by the end of the ramp: exact, or per joint within 0.3° (a joint whose candidates
        # all stay close keeps its glove-time choice a while: hysteresis and memory)
        assert float(err[-5:].max()) < (2e-3 if per_joint else 1e-9), err
        play(list(glove.angles[5:]))
        # the model again (per joint, on some joints its own ridge base, nearly the same)
        assert chosen() in ({"learned", "ridge"} if per_joint else {"learned"})


def test_per_joint_a_joint_nothing_beats_hold_on_is_held() -> None:
    """Two joints: one where a predictor is right, one where it is wrong and hold is right;
    chosen per joint, each gets its own (the mean over the hand would give both the same)."""
    sel = Selector(("hold", "other"), halflife=5.0, joints=2)
    truth = np.array([0.5, 0.5])
    for seq in range(30):
        sel.observe("g", seq, truth)
        # hold: right on joint 1, off on joint 0; other: right on joint 0, far off on joint 1
        cands = np.array([[0.4, 0.5], [0.5, 0.9]])
        name, hand = sel.serve("g", seq, 1, cands)
    assert sel.choice("g", 1) == ("other", "hold") and name == "mixed"
    assert hand == pytest.approx([0.5, 0.5])
    whole = Selector(("hold", "other"), halflife=5.0, joints=2, per_joint=False)
    for seq in range(30):
        whole.observe("g", seq, truth)
        _, hand = whole.serve("g", seq, 1, np.array([[0.4, 0.5], [0.5, 0.9]]))
    assert hand == pytest.approx([0.4, 0.5])  # hold for both: joint 0 worse than it could be


def test_the_served_kalman_is_the_filter_itself() -> None:
    from services.predictor.baselines import kalman_cv
    from services.predictor.selector import KALMAN_RATIO, _kalman

    x = np.random.default_rng(0).normal(size=(50, 20, 7)).cumsum(axis=1)
    for k in (1, 5):
        assert np.allclose(_kalman(x, k), kalman_cv(x, k, np.full(7, KALMAN_RATIO)), atol=1e-9)
