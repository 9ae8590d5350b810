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


def test_switches_to_an_exact_candidate_on_a_ramp_and_back_on_the_glove(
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
    ramp = smooth_ramp(1500)  # fifteen of the selector's half-lives
    play([ramp])
    # constant velocity is exact on a ramp, and so is the constant-velocity Kalman filter
    # once settled: one of them is chosen, and what is served is exact
    assert chosen() in ("constant_velocity", "kalman")
    hands, _ = replay_take(sel, bank, model.normalizer, "g", ramp, k)
    exact = model.normalizer.transform(ramp[20 : 20 + len(hands)])
    assert np.abs(hands[-100:] - exact[-100:]).max() < 1e-4
    play(list(glove.angles[5:]))
    assert chosen() == "learned"


def test_the_served_kalman_is_the_filter_itself() -> None:
    from services.predictor.baselines import kalman_cv
    from services.predictor.selector import KALMAN_RATIO, _kalman

    x = np.random.default_rng(0).normal(size=(50, 20, 7)).cumsum(axis=1)
    for k in (1, 5):
        assert np.allclose(_kalman(x, k), kalman_cv(x, k, np.full(7, KALMAN_RATIO)), atol=1e-9)


def test_the_combination_leans_past_the_best_candidate_when_the_errors_say_which_way() -> None:
    """a = truth + e, b = truth + 2e: both err the same way, a by half as much as b; 2a − b
    would be exact. The affine combination leans that way (a negative weight on b, as far as
    the shrinkage lets it), is scored in hindsight like a candidate and served once it does
    better than the best one."""
    rng = np.random.default_rng(0)
    sel = Selector(("a", "b"))
    name = ""
    for seq in range(400):
        truth = rng.normal(size=7)
        e = rng.normal(size=7) * 0.1
        name, hand = sel.serve("g", seq - 1, 1, np.stack([truth + e, truth + 2 * e]))
        if seq == 10:  # before `combine_after` truths: the selection (a) is served
            assert name == "a" and np.allclose(hand, truth + e)
        sel.observe("g", seq, truth)
    assert name == "combined"
    # S ∝ [[1, 2], [2, 4]], its off-diagonal shrunk by 0.1: w = (11/7, −4/7), error 3/7 of a's
    assert np.allclose(hand - truth, 3 / 7 * e, atol=1e-9)


def test_pooled_without_combination_is_the_earlier_selector() -> None:
    sel = Selector(("a", "b"), per_joint=False, combine=False, halflife=5.0)
    truth = np.zeros(7)
    for seq in range(40):
        sel.observe("g", seq, truth)
        name, hand = sel.serve("g", seq, 1, np.stack([np.full(7, 0.5), np.full(7, 0.01)]))
    assert name == "b" and np.allclose(hand, 0.01)
    assert sel.recent_error("g", 1).shape == (2,)


def test_serve_steps_is_serve_batch_at_every_step_with_the_combination() -> None:
    """The trajectory path (one `serve_steps` over every horizon) serves, per (glove, step),
    exactly what one `serve_batch` per horizon serves, with the per-joint selection, the blend
    and the combination (past `combine_after`, so the combination is served too)."""
    rng = np.random.default_rng(3)
    names = ("a", "b", "c", "d")
    ks, gloves, n_c = (1, 2, 5), ["g0", "g1", "g2"], 4
    one, many = Selector(names), Selector(names)
    walk = np.cumsum(rng.normal(0, 0.05, (120, len(gloves), 7)), axis=0)
    served_names: set[str] = set()
    for seq in range(len(walk)):
        truth = walk[seq]
        one.observe_batch(gloves, [seq] * len(gloves), truth)
        many.observe_batch(gloves, [seq] * len(gloves), truth)
        # candidates for seq + k: the truth to come, each with its own bias and noise
        cands = np.stack(
            [
                np.stack(
                    [
                        walk[min(seq + k, len(walk) - 1)]
                        + 0.02 * (c - 1.5)
                        + rng.normal(0, 0.01 * (c + 1), (len(gloves), 7))
                        for c in range(n_c)
                    ]
                )
                for k in ks
            ]
        )  # (K, C, N, 7)
        per_step, hands = many.serve_steps(gloves, [seq] * len(gloves), ks, cands)
        for i, k in enumerate(ks):
            nm, h = one.serve_batch(gloves, [seq] * len(gloves), k, cands[i])
            assert per_step[i] == nm
            assert np.allclose(hands[i], h, rtol=0, atol=1e-12)
            served_names.update(nm)
    assert "combined" in served_names, served_names
