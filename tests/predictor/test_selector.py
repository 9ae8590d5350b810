"""The selector: scored in hindsight, it follows whichever candidate the motion favours."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pytest
import torch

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


# -- equivalence with the selector as it was before it was vectorized -------------------------
# `selector_reference.py` is a frozen copy of that selector; `selector_replay.npz` is a replay
# of real glove takes through it (written once by `python -m tests.predictor.test_selector`,
# from the code before the change, and committed): inputs and what it served.

REPLAY = Path(__file__).with_name("selector_replay.npz")
REPLAY_KS = (1, 3, 5)


def _codes(names: Sequence[str]) -> dict[str, int]:
    return {n: i for i, n in enumerate((*names, "blend", "combined"))}


def _replay(sel: Any, data: Mapping[str, npt.NDArray[Any]]) -> tuple[F64, npt.NDArray[np.int64]]:
    """The service's calls, tick by tick: each tick every glove sends a sample; a new take is a
    gap (pending targets dropped, queued truths too), otherwise the truth is queued; the gloves
    `present` in the tick's batch have their queued truths scored (coalesced ones: several) and,
    with a full window, are served at every step of `REPLAY_KS`. Returns the hands (T, K, G, 7)
    (NaN: not served) and the names' codes (T, K, G) (−1: not served)."""
    truth, seq, new_take = data["truth"], data["seq"], data["new_take"]
    present, full, cands = data["present"], data["full"], data["cands"].astype(np.float64)
    where = data["cand_index"]  # (G, T): row of `cands` for a served (glove, tick), else −1
    forget_at = data["forget_at"]  # (G,): the tick at which the glove is forgotten (−1: never)
    n_g, n_t = seq.shape
    gloves = [f"g{g}" for g in range(n_g)]
    code = _codes(sel.names)
    hands = np.full((n_t, len(REPLAY_KS), n_g, 7), np.nan)
    names = np.full((n_t, len(REPLAY_KS), n_g), -1, dtype=np.int64)
    queued: dict[int, list[tuple[int, F64]]] = {g: [] for g in range(n_g)}
    for t in range(n_t):
        for g in range(n_g):
            if forget_at[g] == t:
                sel.forget(gloves[g])
            if new_take[g, t]:
                sel.reset_pending(gloves[g])
                queued[g].clear()
            else:
                queued[g].append((int(seq[g, t]), truth[g, t]))
        here = [g for g in range(n_g) if present[g, t]]
        seen = [(gloves[g], q, a) for g in here for q, a in queued[g]]
        for g in here:
            queued[g].clear()
        if seen:
            sel.observe_batch(
                [s[0] for s in seen], [s[1] for s in seen], np.stack([s[2] for s in seen])
            )
        served = [g for g in here if full[g, t]]
        if not served:
            continue
        c = np.stack([cands[where[g, t]] for g in served], axis=2)  # (K, C, N, 7)
        per_step, h = sel.serve_steps(
            [gloves[g] for g in served], [int(seq[g, t]) for g in served], REPLAY_KS, c
        )
        hands[t][:, served] = h
        names[t][:, served] = [[code[n] for n in step] for step in per_step]
    return hands, names


def _write_replay(path: Path) -> None:
    """Real takes (people 001 and 002, three each, one glove per person) through the tiny model's
    candidates (hold, CV, Kalman, ridge, learned), replayed through the frozen selector."""
    from services.predictor.engine import candidate_steps_deg
    from services.predictor.train import train_model
    from tests.predictor.selector_reference import Selector as Reference

    torch.set_num_threads(1)
    model = train_model([FIXTURE], kind="ddpg", signs="all", steps=300, seed=1)
    bank, norm = bank_for_model(model), model.normalizer
    ts = load_takes([FIXTURE], "all")
    people = [[a for t, a in zip(ts.takes, ts.angles, strict=True) if t.user == u][:3]
              for u in ("001", "002")]  # fmt: skip
    n_t = min(sum(len(a) for a in takes) for takes in people)
    rng = np.random.default_rng(16)
    n_g, w = len(people), 20
    seq = np.zeros((n_g, n_t), np.int64)
    new_take = np.zeros((n_g, n_t), bool)
    full = np.zeros((n_g, n_t), bool)
    truth = np.zeros((n_g, n_t, 7))
    where = np.full((n_g, n_t), -1, np.int64)
    present = rng.random((n_g, n_t)) < 0.8  # otherwise coalesced: its truths wait
    rows: list[F64] = []
    for g, takes in enumerate(people):
        stream = np.concatenate(takes)[:n_t]
        truth[g] = norm.transform(stream)
        starts = np.cumsum([0, *(len(a) for a in takes)])[:-1]
        t = 0
        for i, a in enumerate(takes):
            for p in range(len(a)):
                if t >= n_t:
                    break
                seq[g, t] = 1000 * g + 10 * i + t  # a new take: a gap in seq
                new_take[g, t] = p == 0 and i > 0
                if p >= w - 1 and present[g, t]:
                    full[g, t] = True
                    win = stream[starts[i] + p - w + 1 : starts[i] + p + 1][None]
                    cand = norm.transform(candidate_steps_deg(bank, norm, win, REPLAY_KS))
                    where[g, t] = len(rows)
                    rows.append(cand[:, :, 0].astype(np.float32))  # (K, C, 7)
                t += 1
    data: dict[str, Any] = {
        "truth": truth, "seq": seq, "new_take": new_take, "present": present, "full": full,
        "cands": np.stack(rows), "cand_index": where, "forget_at": np.array([-1, n_t // 2]),
        "names": np.array(bank.names),
    }  # fmt: skip
    hands, names = _replay(Reference(bank.names), data)
    np.savez_compressed(path, **data, hands=hands, served=names)


def test_the_replay_of_real_takes_serves_what_the_frozen_selector_served() -> None:
    """The fixture's replay (real takes, the tiny model's five candidates, coalesced truths, a
    gap per take, a glove forgotten midway) serves the same names and hands as the selector
    before it was vectorized did when the fixture was written (the combination is served on
    about 3 % of the joints here, blends on most)."""
    data = dict(np.load(REPLAY))
    hands, names = _replay(Selector(tuple(str(n) for n in data["names"])), data)
    assert (names == data["served"]).all()
    assert np.allclose(hands, data["hands"], rtol=0, atol=1e-12, equal_nan=True)
    # the whole path is exercised: blends, and the combination on some joints (where it is
    # served the hands differ from those of the same replay without it)
    names_c = tuple(str(n) for n in data["names"])
    assert (names == _codes(names_c)["blend"]).any()
    alone, _ = _replay(Selector(names_c, combine=False), data)
    assert (np.abs(hands - alone) > 1e-9).sum() > 100


if __name__ == "__main__":
    _write_replay(REPLAY)
    print(REPLAY, REPLAY.stat().st_size, "bytes")


def _same_as_the_frozen_selector(seed: int, ticks: int, **options: Any) -> set[str]:
    """The served selector and the frozen one driven by the same random calls (every entry
    point: `serve_steps`, `serve_batch`, `serve`, `observe_batch` with coalesced truths and a
    glove twice, `observe`, gaps, restarts, `forget`, `choose`, `recent_error`; an older
    window served again, a dozen targets waiting at once), answering the same at every call.
    Truths arrive in seq order per glove (between restarts), as in the service. Returns the
    names served."""
    from tests.predictor.selector_reference import Selector as Reference

    rng = np.random.default_rng(seed)
    names = ("a", "b", "c", "d", "e")
    new, old = Selector(names, **options), Reference(names, **options)
    gloves = [f"g{i}" for i in range(9)]
    ks = (1, 2, 3, 4, 5)
    seq = {g: int(rng.integers(0, 50)) for g in gloves}
    hand = {g: rng.normal(0.5, 0.1, 7) for g in gloves}
    still = {g: False for g in gloves}
    queued: dict[str, list[tuple[int, F64]]] = {g: [] for g in gloves}
    served: set[str] = set()

    def both(call: str, *args: Any) -> Any:
        a, b = getattr(new, call)(*args), getattr(old, call)(*args)
        if isinstance(a, tuple):
            assert a[0] == b[0], call
            assert np.allclose(a[1], b[1], rtol=0, atol=1e-12), call
            served.update(np.ravel(np.array(a[0], dtype=object)).tolist())
        elif a is not None or b is not None:
            assert np.allclose(a, b, rtol=0, atol=1e-12), call
        return a

    def cands(g: str, k: int) -> F64:
        """Five candidates of the hand k samples on: biased, noisy, correlated; on a still
        glove the first is exact (a zero row in the error moments)."""
        drift = rng.normal(0, 0.02, 7) * k
        out = np.stack(
            [hand[g] + drift * (0.5 + 0.4 * c) + 0.01 * (c - 2) + rng.normal(0, 0.01, 7)
             for c in range(len(names))]
        )  # fmt: skip
        if still[g]:
            out[0] = hand[g]
        return out

    for _ in range(ticks):
        for g in gloves:
            r = rng.random()
            if r < 0.02:  # a gap or a restart: the pending targets go, the errors stay
                seq[g] = seq[g] + 5 if r < 0.01 else 0
                both("reset_pending", g)
                queued[g].clear()
                continue
            if r < 0.025:
                both("forget", g)
            seq[g] += 1
            if rng.random() < 0.02:
                still[g] = not still[g]
            if not still[g]:
                hand[g] = hand[g] + rng.normal(0, 0.02, 7)
            queued[g].append((seq[g], hand[g].copy()))
        here = [g for g in gloves if rng.random() < 0.7]
        rng.shuffle(here)
        seen = [(g, q, a) for g in here for q, a in queued[g]]
        for g in here:
            queued[g].clear()
        if len(seen) == 1 and rng.random() < 0.5:
            both("observe", *seen[0])
        elif seen:
            both("observe_batch", [s[0] for s in seen], [s[1] for s in seen],
                 np.stack([s[2] for s in seen]))  # fmt: skip
        if not here:
            continue
        how = rng.random()
        if how < 0.6:
            c = np.stack([np.stack([cands(g, k) for g in here], axis=1) for k in ks])
            both("serve_steps", here, [seq[g] for g in here], ks, c)
        elif how < 0.8:
            twice = [*here, here[0]]  # a glove twice in one batch
            for k in ks:
                c = np.stack([cands(g, k) for g in twice], axis=1)
                both("serve_batch", twice, [seq[g] for g in twice], k, c)
        else:
            for g in here:
                for k in ks:
                    both("serve", g, seq[g], k, cands(g, k))
        g, k = gloves[int(rng.integers(len(gloves)))], ks[int(rng.integers(len(ks)))]
        r = rng.random()
        if r < 0.03:  # an older window served again: a target below the newest waiting
            both("serve", g, seq[g] - 2, k, cands(g, k))
        elif r < 0.04:  # a dozen targets ahead, none scored yet: more than a ring's 8 places
            for q in range(seq[g] + 1, seq[g] + 13):
                both("serve", g, q, 5, cands(g, 5))
        assert (g in new) == (g in old)
        assert new.choose(g, k) == old.choose(g, k)
        both("recent_error", g, k)
    return served


def test_the_served_selector_answers_as_the_frozen_one_at_every_call() -> None:
    served = _same_as_the_frozen_selector(0, 400)
    assert {"combined", "blend", "a"} <= served, served


@pytest.mark.parametrize(
    "options",
    [
        {"per_joint": False, "combine": False, "halflife": 25.0},  # the earlier selector
        {"per_joint": False},
        {"combine": False},
        {"blend": 0.0, "margin": 0.0},
        {"warmup": 5, "prior": "c", "combine_after": 3, "shrink": 0.0},
        {"max_gloves": 4},  # gloves evicted, the oldest first
    ],
)
def test_the_served_selector_answers_as_the_frozen_one_with_other_settings(
    options: dict[str, Any],
) -> None:
    _same_as_the_frozen_selector(1, 150, **options)
