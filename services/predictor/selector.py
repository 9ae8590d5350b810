"""Never worse than the simple thing: every candidate scored in hindsight, the best one served.

Per glove and horizon, every candidate (hold, constant velocity, Kalman, ridge, the learned
model) predicts the hand k samples ahead; when the true sample with that seq arrives, each
candidate's squared error (normalized units, mean over the joints: the evaluation's measure)
enters an exponentially weighted average. The served prediction is the candidate with the lowest
recent error, with hysteresis so that noise does not make it flap. The service and
`greentwin predictor evaluate --predictors served` use this same class (pure logic, no I/O).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from services.predictor.baselines import ConstantVelocity, Hold, kalman_cv
from services.predictor.model import PredictorModel, residual_base

F64 = npt.NDArray[np.float64]
PredictFn = Callable[[npt.NDArray[np.floating], int], F64]
# q/r of the served Kalman filter per joint (normalized units); the evaluation tunes its own
# `kalman` on training people, the service has no training data, so one fixed moderate value.
KALMAN_RATIO = 1e-2
BLEND = "blend"


@dataclass(frozen=True)
class CandidateBank:
    """Named predictors of normalized windows (N, w, 7) → hands (N, 7), called together."""

    names: tuple[str, ...]
    fns: tuple[PredictFn, ...]

    def predict(self, x: npt.NDArray[np.floating], k: int) -> F64:
        """All candidates for a batch: (C, N, 7)."""
        return np.stack([f(x, k) for f in self.fns])

    def index(self, name: str) -> int:
        return self.names.index(name)


def _kalman(x: npt.NDArray[np.floating], k: int) -> F64:
    return kalman_cv(x, k, np.full(x.shape[2], KALMAN_RATIO))


def bank_for_model(model: PredictorModel | None) -> CandidateBank:
    """What the service serves from: the simple predictors, the model's ridge base (improved
    form) and the model itself."""
    names: list[str] = ["hold", "constant_velocity", "kalman"]
    fns: list[PredictFn] = [Hold().predict, ConstantVelocity().predict, _kalman]
    if model is not None:
        parts = model.residual
        if parts is not None:
            names.append("ridge")
            fns.append(lambda x, k: residual_base(x, k, parts))
        names.append("learned")
        fns.append(model.predict)
    return CandidateBank(tuple(names), tuple(fns))


@dataclass
class _State:
    """One glove at one horizon."""

    err: F64  # exponentially weighted squared error per candidate
    seen: int = 0  # truths scored
    chosen: int = 0
    pending: dict[int, F64] = field(default_factory=dict)  # target seq → candidates (C, 7)


class Selector:
    """Scores candidates per glove and horizon in hindsight; serves the best recent one.

    `halflife` (samples) sets how far back the errors count; a candidate replaces the served
    one only when its recent error is below (1 − `margin`) of the served one's. Until
    `warmup` truths have been scored the `prior` candidate (the learned model when present) is
    served: it is the best on average on the data it was trained for. With `blend` > 0 the
    candidates whose recent error is within `blend_within` × the best are averaged with
    weights ∝ error^−blend (two near-equal predictors with different errors average out
    some of them); blend = 2, within 1.2 were chosen on the validation people 013–015
    (20 and 100 ms), never on the test people.
    """

    def __init__(
        self,
        names: Sequence[str],
        *,
        prior: str | None = None,
        halflife: float = 25.0,
        margin: float = 0.1,
        warmup: int = 5,
        blend: float = 2.0,
        blend_within: float = 1.2,
        max_gloves: int = 100_000,
    ) -> None:
        self.names = tuple(names)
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
            st = per[k] = _State(np.zeros(len(self.names)), chosen=self.prior)
        return st

    def forget(self, glove: str) -> None:
        self._state.pop(glove, None)

    def reset_pending(self, glove: str) -> None:
        """The stream restarted (gap, restart, new take): what was aimed at later seqs will
        never be scored in the same frame; the recent errors stay (same glove)."""
        for st in self._state.get(glove, {}).values():
            st.pending.clear()

    def observe(self, glove: str, seq: int, truth: F64) -> None:
        """The true (normalized) hand of sample `seq` arrived: score what predicted it."""
        for st in self._state.get(glove, {}).values():
            if not st.pending:
                continue
            preds = st.pending.pop(seq, None)
            if len(st.pending) > 64 or (st.pending and min(st.pending) < seq):
                # targets the stream skipped (gaps, drops): never scored
                st.pending = {s: p for s, p in st.pending.items() if s > seq}
            if preds is None:
                continue
            e = np.mean((preds - truth[None, :]) ** 2, axis=1)
            st.err = self.decay * st.err + (1.0 - self.decay) * e
            st.seen += 1
            self._update_choice(st)

    def _update_choice(self, st: _State) -> None:
        if st.seen < self.warmup:
            return
        best = int(np.argmin(st.err))
        if st.err[best] < (1.0 - self.margin) * st.err[st.chosen]:
            st.chosen = best

    def choose(self, glove: str, k: int) -> int:
        return self._get(glove, k).chosen

    def remember(self, glove: str, seq: int, k: int, candidates: F64) -> None:
        """Candidates (C, 7) made from the window ending at `seq`, aimed at seq + k."""
        self._get(glove, k).pending[seq + k] = candidates

    def serve(self, glove: str, seq: int, k: int, candidates: F64) -> tuple[str, F64]:
        """Remember the candidates and return what to serve: its name and the hand. The name is
        a candidate's, or "blend" when several recent near-best ones are weighted together."""
        self.remember(glove, seq, k, candidates)
        st = self._get(glove, k)
        if self.blend > 0 and st.seen >= self.warmup:
            w = self.weights(st)
            if np.count_nonzero(w) > 1:
                return BLEND, np.asarray(w @ candidates, np.float64)
        return self.names[st.chosen], candidates[st.chosen]

    def weights(self, st: _State) -> F64:
        """Blend weights ∝ error^−blend over the candidates within 2× of the best."""
        e = np.maximum(st.err, 1e-12)
        w = np.where(e <= self.blend_within * e.min(), e ** (-self.blend), 0.0)
        out: F64 = w / w.sum()
        return out

    def recent_error(self, glove: str, k: int) -> F64:
        return self._get(glove, k).err.copy()
