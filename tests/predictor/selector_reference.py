"""A frozen copy of the selector as it was before it was vectorized (main at 48d7e06,
`services/predictor/selector.py`: `_State` and `Selector`, verbatim apart from this docstring
and the imports). The equivalence tests (`test_selector.py`) and the fixture
`selector_replay.npz` hold the served selector to it: same names, same hands (to float
rounding). Not used by the service; do not change it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]
BLEND = "blend"
COMBINED = "combined"


@dataclass
class _State:
    """One glove at one horizon."""

    err: F64  # exponentially weighted squared error per candidate (C, J): J = 1 or per joint
    chosen: npt.NDArray[np.intp]  # the served candidate (J,)
    seen: int = 0  # truths scored
    # target seq → candidates (C, 7), and with `combine` the combination's hand as row C
    pending: dict[int, F64] = field(default_factory=dict)
    # with combine: the candidates' errors' second moments (J, C, C), the combination's own
    # recent error (J,); both start at zero, as `err` does (the same weighting)
    cov: F64 = field(default_factory=lambda: np.zeros((0, 0, 0)))
    comb_err: F64 = field(default_factory=lambda: np.zeros(0))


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
    test people or the reported synthetic seed.

    `per_joint`: errors, choices and blends per joint (the thumb may be served by another
    candidate than the index finger) instead of over the mean of the joints.

    `combine`: per joint, the candidates' hindsight errors' second moments S (C × C,
    exponentially weighted) give the affine combination with the least expected squared error,
    w = S⁻¹1 / 1ᵀS⁻¹1 (Bates–Granger; weights sum to 1 and may be negative, so the
    combination can lean past the best candidate where the others' errors tell which way it
    errs), S's off-diagonal shrunk by `shrink` toward the inverse-variance weights (S alone is
    near-singular: the candidates' errors are highly correlated). Once `combine_after` truths
    are scored the combination is a further prediction scored in hindsight like the others,
    and served for a joint only while its own recent error is at most the best single
    candidate's there; otherwise the selection and blend above are served.

    Defaults (per joint, combined, half-life 100 samples, shrink 0.1, after 25 truths) were
    chosen like the ones above, on the validation people 013–015 and synthetic seed 1 at 20 and
    100 ms (docs/bench/predictor.md): against the earlier default (pooled over the joints,
    no combination, half-life 25) they cut the served error on 013–015 from 0.622 to 0.573 ×
    hold at 20 ms and from 0.484 to 0.457 × at 100 ms.
    """

    def __init__(
        self,
        names: Sequence[str],
        *,
        prior: str | None = None,
        halflife: float = 100.0,
        margin: float = 0.1,
        warmup: int = 1,
        blend: float = 2.0,
        blend_within: float = 1.2,
        per_joint: bool = True,
        combine: bool = True,
        shrink: float = 0.1,
        combine_after: int = 25,
        max_gloves: int = 100_000,
    ) -> None:
        self.names = tuple(names)
        self.per_joint = per_joint
        self.combine = combine
        self.shrink = shrink
        self.combine_after = combine_after
        self.n_cols = 7 if per_joint else 1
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
            n_c, n_j = len(self.names), self.n_cols
            st = per[k] = _State(
                np.zeros((n_c, n_j)), chosen=np.full(n_j, self.prior, dtype=np.intp)
            )
            if self.combine:
                st.cov, st.comb_err = np.zeros((n_j, n_c, n_c)), np.zeros(n_j)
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
        n_c = len(self.names)
        d_all = np.stack(preds) - truths[rows][:, None, :]  # (M, C[+1], 7)
        d = d_all[:, :n_c]
        e = d**2
        if not self.per_joint:
            e = e.mean(axis=2, keepdims=True)  # (M, C, 1)
        outer = e_comb = None
        if self.combine:
            outer = np.einsum("mcj,mdj->mjcd", d, d)  # (M, 7, C, C)
            e_comb = d_all[:, n_c, :] ** 2  # (M, 7)
            if not self.per_joint:
                outer = outer.mean(axis=1, keepdims=True)
                e_comb = e_comb.mean(axis=1, keepdims=True)
        if len({id(st) for st in hit}) < len(hit):  # a glove twice in one batch: in order
            for i, st in enumerate(hit):
                self._update(
                    [st],
                    e[i : i + 1],
                    None if outer is None else outer[i : i + 1],
                    None if e_comb is None else e_comb[i : i + 1],
                )
            return
        self._update(hit, e, outer, e_comb)

    def _update(
        self, states: Sequence[_State], e: F64, outer: F64 | None, e_comb: F64 | None
    ) -> None:
        a = 1.0 - self.decay
        new = self.decay * np.stack([st.err for st in states]) + a * e  # (M, C, J)
        chosen = np.stack([st.chosen for st in states])  # (M, J)
        best = np.argmin(new, axis=1)  # (M, J)
        at_best = np.take_along_axis(new, best[:, None, :], axis=1)[:, 0]
        at_chosen = np.take_along_axis(new, chosen[:, None, :], axis=1)[:, 0]
        seen = np.array([st.seen + 1 for st in states])
        switch = (at_best < (1.0 - self.margin) * at_chosen) & (seen >= self.warmup)[:, None]
        chosen = np.where(switch, best, chosen)
        for i, st in enumerate(states):
            st.err, st.chosen, st.seen = new[i], chosen[i], int(seen[i])
        if outer is not None and e_comb is not None:
            cov = self.decay * np.stack([st.cov for st in states]) + a * outer
            comb = self.decay * np.stack([st.comb_err for st in states]) + a * e_comb
            for i, st in enumerate(states):
                st.cov, st.comb_err = cov[i], comb[i]

    def choose(self, glove: str, k: int) -> int:
        """The served candidate (per joint: the one serving the most joints)."""
        return int(np.bincount(self._get(glove, k).chosen).argmax())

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
        targets = [seq + k for seq in seqs]
        return self._serve(states, targets, per_glove)

    def serve_steps(
        self, gloves: Sequence[str], seqs: Sequence[int], ks: Sequence[int], candidates: F64
    ) -> tuple[list[list[str]], F64]:
        """`serve_batch` at every horizon of `ks` in one pass: candidates (K, C, N, 7) →
        served names per horizon and hands (K, N, 7); each (glove, horizon) is its own state,
        exactly as with one `serve_batch` per horizon (selection, blend and combination)."""
        n = len(gloves)
        states = [self._get(g, k) for k in ks for g in gloves]
        rows = np.transpose(candidates, (0, 2, 1, 3)).reshape(
            len(ks) * n, *candidates.shape[1:2], -1
        )
        targets = [seqs[i % n] + ks[i // n] for i in range(len(states))]
        names, hands = self._serve(states, targets, rows)
        return [names[i * n : (i + 1) * n] for i in range(len(ks))], hands.reshape(len(ks), n, -1)

    def _serve(
        self, states: Sequence[_State], targets: Sequence[int], per_row: F64
    ) -> tuple[list[str], F64]:
        """The choice for each state from its candidates (M, C, 7), remembered (with the
        combination, when `combine`) to be scored at its target seq: names and hands (M, 7)."""
        n_j = per_row.shape[2]
        chosen = np.stack([st.chosen for st in states])  # (M, J)
        if chosen.shape[1] != n_j:
            chosen = np.repeat(chosen, n_j, axis=1)  # pooled: one choice for every joint
        hands: F64 = np.take_along_axis(per_row, chosen[:, None, :], axis=1)[:, 0].copy()
        single = (chosen == chosen[:, :1]).all(axis=1)
        names = [self.names[c[0]] if one else BLEND for c, one in zip(chosen, single, strict=True)]
        err = np.stack([st.err for st in states])  # (M, C, J)
        if self.blend > 0:
            ready = np.array([st.seen >= self.warmup for st in states])
            if ready.any():
                er = np.maximum(err, 1e-12)
                w = np.where(
                    er <= self.blend_within * er.min(axis=1, keepdims=True),
                    er ** (-self.blend),
                    0.0,
                )
                w /= w.sum(axis=1, keepdims=True)
                mixed = ((w > 0).sum(axis=1) > 1).any(axis=1)  # (M,)
                use = ready & mixed
                w = np.broadcast_to(w, (*w.shape[:2], n_j))
                hands[use] = np.einsum("ncj,ncj->nj", w[use], per_row[use])
                names = [BLEND if u else nm for u, nm in zip(use, names, strict=True)]
        if not self.combine:
            for st, target, c in zip(states, targets, per_row, strict=True):
                st.pending[target] = c
            return names, hands
        # the combination (see the class): computed, remembered to be scored, served per joint
        # where its own recent error is at most the best candidate's
        comb = hands.copy()  # until a combination exists, the selection stands in for it
        ready = np.array([st.seen >= self.combine_after for st in states])
        if ready.any():
            cov = np.stack([st.cov for st, r in zip(states, ready, strict=True) if r])
            diag = np.einsum("njcc->njc", cov)
            eye = np.eye(cov.shape[-1])
            reg = (1.0 - self.shrink) * cov + self.shrink * diag[..., None] * eye
            reg += (1e-12 * diag.mean(axis=-1) + 1e-300)[..., None, None] * eye
            w = np.linalg.solve(reg, np.ones((*reg.shape[:-1], 1)))[..., 0]  # (R, J, C)
            w /= w.sum(axis=-1, keepdims=True)
            w = np.broadcast_to(np.transpose(w, (0, 2, 1)), (len(w), w.shape[2], n_j))
            comb[ready] = np.einsum("ncj,ncj->nj", w, per_row[ready])
        remembered = np.concatenate([per_row, comb[:, None, :]], axis=1)  # (M, C + 1, 7)
        for st, target, row in zip(states, targets, remembered, strict=True):
            st.pending[target] = row
        comb_err = np.stack([st.comb_err for st in states])  # (M, J)
        use_c = ready[:, None] & (comb_err <= err.min(axis=1))
        if use_c.shape[1] != n_j:
            use_c = np.repeat(use_c, n_j, axis=1)
        if not use_c.any():
            return names, hands
        out: F64 = np.where(use_c, comb, hands)
        every, some = use_c.all(axis=1), use_c.any(axis=1)
        for i in np.flatnonzero(some):
            names[i] = COMBINED if every[i] else BLEND
        return names, out

    def recent_error(self, glove: str, k: int) -> F64:
        """Per candidate, the recent error (mean over the joints when scored per joint)."""
        out: F64 = self._get(glove, k).err.mean(axis=1)
        return out
