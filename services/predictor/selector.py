"""Never worse than the simple thing: every candidate scored in hindsight, the best one served.

Per glove and horizon, every candidate (hold, constant velocity, Kalman, ridge, the learned
model) predicts the hand k samples ahead; when the true sample with that seq arrives, each
candidate's squared error per joint (normalized units) enters an exponentially weighted
average. Each joint is served by the candidate with its lowest recent error, with hysteresis so
that noise does not make it flap: where nothing beats hold on a joint (a thumb that hardly
moves, the roll spinning near pitch ±90°) that joint is held while the others are predicted.
The service and `greentwin predictor evaluate --predictors served` use this same class (pure
logic, no I/O).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from services.predictor.baselines import ConstantVelocity, Hold, kalman_cv
from services.predictor.model import PredictorModel, residual_base, residual_base_steps

F64 = npt.NDArray[np.float64]
PredictFn = Callable[[npt.NDArray[np.floating], int], F64]
StepsFn = Callable[[npt.NDArray[np.floating], Sequence[int]], F64]
# q/r of the served Kalman filter per joint (normalized units); the evaluation tunes its own
# `kalman` on training people, the service has no training data, so one fixed moderate value.
KALMAN_RATIO = 1e-2
BLEND = "blend"
MIXED = "mixed"  # per joint: different candidates for different joints


@dataclass(frozen=True)
class CandidateBank:
    """Named predictors of normalized windows (N, w, 7) → hands (N, 7), called together;
    `steps` (optional, one per candidate) answers several horizons at once (K, N, 7)."""

    names: tuple[str, ...]
    fns: tuple[PredictFn, ...]
    steps: tuple[StepsFn | None, ...] = ()

    def predict(self, x: npt.NDArray[np.floating], k: int) -> F64:
        """All candidates for a batch: (C, N, 7)."""
        return np.stack([f(x, k) for f in self.fns])

    def predict_steps(self, x: npt.NDArray[np.floating], ks: Sequence[int]) -> F64:
        """All candidates at every horizon of `ks` for a batch: (K, C, N, 7)."""
        per: list[F64] = []
        for i, f in enumerate(self.fns):
            many = self.steps[i] if i < len(self.steps) else None
            per.append(many(x, ks) if many is not None else np.stack([f(x, k) for k in ks]))
        return np.stack(per, axis=1)

    def index(self, name: str) -> int:
        return self.names.index(name)


@functools.cache
def _kalman_coef(w: int, j: int, k: int) -> F64:
    """With fixed q/r the filter's gains do not depend on the data and its estimate is linear
    in the window (no offset): its weights per lag and joint, from the unit windows."""
    basis = np.repeat(np.eye(w)[:, :, None], j, axis=2)  # (w windows, w lags, j)
    coef: F64 = kalman_cv(basis, k, np.full(j, KALMAN_RATIO))  # (w, j)
    return coef


def _kalman(x: npt.NDArray[np.floating], k: int) -> F64:
    """`kalman_cv` at q/r = KALMAN_RATIO as one weighted sum (the loop costs ~0.3 ms/call)."""
    out: F64 = np.einsum("ntj,tj->nj", np.asarray(x, np.float64), _kalman_coef(*x.shape[1:], k))
    return out


def _kalman_steps(x: npt.NDArray[np.floating], ks: Sequence[int]) -> F64:
    coef = _kalman_steps_coef(*x.shape[1:], tuple(ks))  # (j, w, K)
    z = np.transpose(np.asarray(x, np.float64), (2, 0, 1))  # (j, N, w)
    out: F64 = np.transpose(z @ coef, (2, 1, 0))  # (K, N, j), BLAS rather than einsum
    return out


@functools.cache
def _kalman_steps_coef(w: int, j: int, ks: tuple[int, ...]) -> F64:
    coef: F64 = np.stack([_kalman_coef(w, j, k) for k in ks], axis=2).transpose(1, 0, 2)
    return np.ascontiguousarray(coef)


def _hold_steps(x: npt.NDArray[np.floating], ks: Sequence[int]) -> F64:
    last = np.asarray(x[:, -1, :], np.float64)
    return np.broadcast_to(last, (len(ks), *last.shape)).copy()


def _cv_steps(x: npt.NDArray[np.floating], ks: Sequence[int]) -> F64:
    last = np.asarray(x[:, -1, :], np.float64)
    step = last - np.asarray(x[:, -2, :], np.float64)
    out: F64 = last[None] + np.asarray(ks, np.float64)[:, None, None] * step[None]
    return out


def bank_for_model(model: PredictorModel | None) -> CandidateBank:
    """What the service serves from: the simple predictors, the model's ridge base (improved
    form) and the model itself; each also at several horizons in one call."""
    names: list[str] = ["hold", "constant_velocity", "kalman"]
    fns: list[PredictFn] = [Hold().predict, ConstantVelocity().predict, _kalman]
    steps: list[StepsFn | None] = [_hold_steps, _cv_steps, _kalman_steps]
    if model is not None:
        parts = model.residual
        if parts is not None:
            names.append("ridge")
            fns.append(lambda x, k: residual_base(x, k, parts))
            steps.append(lambda x, ks: residual_base_steps(x, ks, parts))
        names.append("learned")
        fns.append(model.predict)
        steps.append(model.predict_steps)
    return CandidateBank(tuple(names), tuple(fns), tuple(steps))


@dataclass
class _State:
    """One glove at one horizon."""

    err: F64  # exponentially weighted squared error per candidate and joint group (C, G)
    chosen: npt.NDArray[np.int64]  # the served candidate per joint group (G,)
    seen: int = 0  # truths scored
    pending: dict[int, F64] = field(default_factory=dict)  # target seq → candidates (C, 7)


class Selector:
    """Scores candidates per glove and horizon in hindsight; serves the best recent one.

    `halflife` (samples) sets how far back the errors count; a candidate replaces the served
    one only when its recent error is below (1 − `margin`) of the served one's. Until
    `warmup` truths have been scored the `prior` candidate is served (default: the first, hold:
    before any evidence, the simple thing; a learned model far off on a new glove would
    otherwise cost more in its first predictions than it gains later). With `blend` > 0 the
    candidates whose recent error is within `blend_within` × the best are averaged with
    weights ∝ error^−blend (two near-equal predictors with different errors average out
    some of them). blend = 2, within 1.2, warmup 1 and hold first were chosen on the glove's
    validation people 013–015 and on synthetic motion of seed 1 (20 and 100 ms), never on the
    test people or the reported synthetic seed. `per_joint` (default) scores and chooses per
    joint; off, on the mean over the joints (one choice for the whole hand, as before issue
    16). Per joint is never worse than hold on a joint by construction, which one choice for
    the hand is not; on the validation people 013–015, end to end at the twin (offline, the
    real service and sampler at edge-like delays) it served 0.54 of raw within takes against
    0.56, and 0.52 against 0.52 at cloud-like delays.
    """

    def __init__(
        self,
        names: Sequence[str],
        *,
        prior: str | None = None,
        halflife: float = 25.0,
        margin: float = 0.1,
        warmup: int = 1,
        blend: float = 2.0,
        blend_within: float = 1.2,
        max_gloves: int = 100_000,
        per_joint: bool = True,
        joints: int = 7,
    ) -> None:
        self.names = tuple(names)
        self.joints = joints
        self.groups = joints if per_joint else 1
        self.blend = blend
        self.blend_within = blend_within
        self.prior = self.names.index(prior) if prior in self.names else 0
        self.decay = 0.5 ** (1.0 / halflife)
        self.margin = margin
        self.warmup = warmup
        self.max_gloves = max_gloves
        self._state: dict[str, dict[int, _State]] = {}

    def _get(self, glove: str, k: int) -> _State:
        per = self._state.get(glove)
        if per is None:
            if len(self._state) >= self.max_gloves:  # bounded: forget the oldest glove
                self._state.pop(next(iter(self._state)))
            per = self._state[glove] = {}
        st = per.get(k)
        if st is None:
            st = per[k] = _State(
                np.zeros((len(self.names), self.groups)),
                np.full(self.groups, self.prior, dtype=np.int64),
            )
        return st

    def __contains__(self, glove: object) -> bool:
        return glove in self._state

    def forget(self, glove: str) -> None:
        self._state.pop(glove, None)

    def reset_pending(self, glove: str) -> None:
        """The stream restarted (gap, restart, new take): what was aimed at later seqs will
        never be scored in the same frame; the recent errors stay (same glove)."""
        for st in self._state.get(glove, {}).values():
            st.pending.clear()

    def observe(self, glove: str, seq: int, truth: F64) -> None:
        """The true (normalized) hand of sample `seq` arrived: score what predicted it."""
        self.observe_batch([glove], [seq], truth[None, :])

    def observe_batch(self, gloves: Sequence[str], seqs: Sequence[int], truths: F64) -> None:
        """Several true samples (N, 7) at once (one glove may appear several times, in seq
        order): every candidate aimed at them is scored, the choices updated."""
        hit: list[_State] = []
        preds: list[F64] = []
        rows: list[int] = []
        for i, (glove, seq) in enumerate(zip(gloves, seqs, strict=True)):
            for st in self._state.get(glove, {}).values():
                if not st.pending:
                    continue
                got = st.pending.pop(seq, None)
                if st.pending and (len(st.pending) > 64 or next(iter(st.pending)) < seq):
                    # targets the stream skipped (gaps, drops): never scored
                    st.pending = {s: p for s, p in st.pending.items() if s > seq}
                if got is not None:
                    hit.append(st)
                    preds.append(got)
                    rows.append(i)
        if not hit:
            return
        sq = (np.stack(preds) - truths[rows][:, None, :]) ** 2  # (M, C, J)
        e = sq if self.groups > 1 else np.mean(sq, axis=2, keepdims=True)  # (M, C, G)
        if len({id(st) for st in hit}) < len(hit):  # a glove twice in one batch: in order
            for st, row in zip(hit, e, strict=True):
                self._update([st], row[None, :])
            return
        self._update(hit, e)

    def _update(self, states: Sequence[_State], e: F64) -> None:
        old = np.stack([st.err for st in states])  # (M, C, G)
        new = self.decay * old + (1.0 - self.decay) * e
        chosen = np.stack([st.chosen for st in states])  # (M, G)
        best = np.argmin(new, axis=1)  # (M, G)
        at_best = np.take_along_axis(new, best[:, None, :], axis=1)[:, 0]
        at_chosen = np.take_along_axis(new, chosen[:, None, :], axis=1)[:, 0]
        switch = at_best < (1.0 - self.margin) * at_chosen
        for st, row, b, sw in zip(states, new, best, switch, strict=True):
            st.err = row
            st.seen += 1
            if st.seen >= self.warmup:
                st.chosen = np.where(sw, b, st.chosen)

    def choose(self, glove: str, k: int) -> int:
        """The served candidate (per joint: the one serving the most joints)."""
        return int(np.bincount(self._get(glove, k).chosen).argmax())

    def choice(self, glove: str, k: int) -> tuple[str, ...]:
        """The served candidate of each joint."""
        per = np.resize(self._get(glove, k).chosen, self.joints)
        return tuple(self.names[int(c)] for c in per)

    def serve(self, glove: str, seq: int, k: int, candidates: F64) -> tuple[str, F64]:
        """Remember the candidates (C, 7) made from the window ending at `seq` (aimed at
        seq + k) and return what to serve: a candidate's name, or "blend" when several recent
        near-best ones are weighted together, and the hand."""
        names, hands = self.serve_batch([glove], [seq], k, candidates[:, None, :])
        return names[0], hands[0]

    def serve_batch(
        self, gloves: Sequence[str], seqs: Sequence[int], k: int, candidates: F64
    ) -> tuple[list[str], F64]:
        """Candidates (C, N, 7) for N gloves at horizon k → served names and hands (N, 7)."""
        states = [self._get(g, k) for g in gloves]
        per_glove = np.transpose(candidates, (1, 0, 2))  # (N, C, 7)
        for st, seq, c in zip(states, seqs, per_glove, strict=True):
            st.pending[seq + k] = c
        return self._serve(states, per_glove)

    def serve_steps(
        self, gloves: Sequence[str], seqs: Sequence[int], ks: Sequence[int], candidates: F64
    ) -> tuple[list[list[str]], F64]:
        """`serve_batch` at every horizon of `ks` in one pass: candidates (K, C, N, 7) →
        served names per horizon and hands (K, N, 7); each (glove, horizon) is its own state,
        exactly as with one `serve_batch` per horizon."""
        n = len(gloves)
        states = [self._get(g, k) for k in ks for g in gloves]
        rows = np.transpose(candidates, (0, 2, 1, 3)).reshape(
            len(ks) * n, *candidates.shape[1:2], -1
        )
        for i, (st, c) in enumerate(zip(states, rows, strict=True)):
            st.pending[seqs[i % n] + ks[i // n]] = c
        names, hands = self._serve(states, rows)
        return [names[i * n : (i + 1) * n] for i in range(len(ks))], hands.reshape(len(ks), n, -1)

    def _serve(self, states: Sequence[_State], per_row: F64) -> tuple[list[str], F64]:
        """The choice for each state from its candidates (M, C, 7): names and hands (M, 7)."""
        j = per_row.shape[2]
        chosen = np.stack([st.chosen for st in states])  # (M, G)
        cj = np.repeat(chosen, j // chosen.shape[1], axis=1)  # (M, J): the candidate per joint
        hands: F64 = np.take_along_axis(per_row, cj[:, None, :], axis=1)[:, 0].copy()
        names = [self._name(row) for row in cj]
        if self.blend > 0:
            ready = np.array([st.seen >= self.warmup for st in states])
            if ready.any():
                err = np.maximum(np.stack([st.err for st in states]), 1e-12)  # (M, C, G)
                w = np.where(
                    err <= self.blend_within * err.min(axis=1, keepdims=True),
                    err ** (-self.blend),
                    0.0,
                )
                w /= w.sum(axis=1, keepdims=True)
                use = ready[:, None] & ((w > 0).sum(axis=1) > 1)  # (M, G): several near-best
                wj = np.repeat(w, j // w.shape[2], axis=2)  # (M, C, J)
                usej = np.repeat(use, j // use.shape[1], axis=1)  # (M, J)
                hands = np.where(usej, np.einsum("ncj,ncj->nj", wj, per_row), hands)
                names = [BLEND if u.any() else n for u, n in zip(usej, names, strict=True)]
        return names, hands

    def _name(self, per_joint: npt.NDArray[np.int64]) -> str:
        first = int(per_joint[0])
        return self.names[first] if (per_joint == first).all() else MIXED

    def recent_error(self, glove: str, k: int) -> F64:
        """Each candidate's recent error (C,): the mean over the joints."""
        out: F64 = self._get(glove, k).err.mean(axis=1)
        return out
