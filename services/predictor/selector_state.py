"""The selector's state as arrays: one row ("slot") per (glove, horizon), so that scoring and
serving a batch are a few numpy operations over every row at once instead of a Python loop
over per-(glove, horizon) objects (`selector.py` says what the numbers mean).

Each slot holds the recent errors (C, J), the served candidate per column (J,), the number of
truths scored, with the combination its errors' second moments (symmetric: their upper
triangles packed, (C·(C + 1)/2, J)) and its own recent error (J,), and the predictions waiting
for their truth: a first-in first-out ring of (target seq, candidates (C[+1], 7)) in
increasing target order (the service remembers each (glove, horizon)'s targets in increasing
order: it serves each glove's newest sample, and a gap or restart drops them; a target below
the newest waiting is put in its place). Rings start with 8 places (five steps wait at most
five targets) and double when one is full. Slots of forgotten gloves are reused.
"""

from __future__ import annotations

from typing import TypeVar

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]
INTP = npt.NDArray[np.intp]
A = TypeVar("A", bound=npt.NDArray[np.generic])


class SlotArrays:
    """Per-slot arrays, grown by doubling; `new()` hands out a zeroed slot."""

    def __init__(self, n_c: int, n_j: int, prior: int, *, combine: bool, ring: int = 8) -> None:
        self.n_c, self.n_j, self.prior, self.combine = n_c, n_j, prior, combine
        self.width = n_c + 1 if combine else n_c  # remembered rows: candidates [+ combination]
        self.cap = 0
        self.ring = ring
        self.err: F64 = np.zeros((0, n_c, n_j))
        self.chosen: INTP = np.zeros((0, n_j), dtype=np.intp)
        self.seen: I64 = np.zeros(0, dtype=np.int64)
        # the upper triangle of each column's moments, packed: pair p = (pairs[0][p], pairs[1][p])
        self.pairs = np.triu_indices(n_c)
        self.cov: F64 = np.zeros((0, len(self.pairs[0]), n_j))  # (S, P, J)
        self.comb_err: F64 = np.zeros((0, n_j))
        self.p_tgt: I64 = np.zeros((0, ring), dtype=np.int64)  # target seq per ring place
        self.p_row: F64 = np.zeros((0, ring, self.width, 7))
        self.p_head: I64 = np.zeros(0, dtype=np.int64)  # ring place of the oldest target
        self.p_count: I64 = np.zeros(0, dtype=np.int64)  # targets waiting
        self._free: list[int] = []  # a stack of unused slots

    def new(self) -> int:
        if not self._free:
            self._grow(max(64, 2 * self.cap))
        s = self._free.pop()
        self.err[s] = 0.0
        self.chosen[s] = self.prior
        self.seen[s] = 0
        if self.combine:
            self.cov[s] = 0.0
            self.comb_err[s] = 0.0
        self.p_head[s] = self.p_count[s] = 0
        return s

    def free(self, slots: list[int]) -> None:
        self.p_count[slots] = 0
        self._free.extend(slots)

    def _grow(self, cap: int) -> None:
        def more(a: A) -> A:
            out: A = np.zeros((cap, *a.shape[1:]), dtype=a.dtype)  # type: ignore[assignment]
            out[: len(a)] = a
            return out

        old = self.cap
        self.err, self.chosen, self.seen = more(self.err), more(self.chosen), more(self.seen)
        if self.combine:
            self.cov, self.comb_err = more(self.cov), more(self.comb_err)
        self.p_tgt, self.p_row = more(self.p_tgt), more(self.p_row)
        self.p_head, self.p_count = more(self.p_head), more(self.p_count)
        self.cap = cap
        self._free = list(range(cap - 1, old - 1, -1)) + self._free  # the lowest on top

    def _grow_ring(self) -> None:
        """Every ring twice as long, each slot's targets moved to places 0…count−1."""
        r = self.ring
        order = (self.p_head[:, None] + np.arange(r)[None, :]) % r  # (S, r)
        rows = np.arange(self.cap)[:, None]
        tgt = np.zeros((self.cap, 2 * r), dtype=np.int64)
        row = np.zeros((self.cap, 2 * r, self.width, 7))
        tgt[:, :r] = self.p_tgt[rows, order]
        row[:, :r] = self.p_row[rows, order]
        self.p_tgt, self.p_row, self.ring = tgt, row, 2 * r
        self.p_head[:] = 0

    # -- the waiting predictions ------------------------------------------------------------
    def take(self, slots: INTP, seqs: I64) -> tuple[npt.NDArray[np.bool_], F64]:
        """The truth of `seqs` arrived for `slots` (no slot twice): every target up to it is
        dropped (it will never be scored), and the one aimed at it, if any, returned. Returns
        which slots had one, and those rows (H, width, 7)."""
        r = self.ring
        count = self.p_count[slots]
        head = self.p_head[slots]
        places = (head[:, None] + np.arange(r)[None, :]) % r  # (M, r), oldest first
        tgt = self.p_tgt[slots[:, None], places]
        waiting = np.arange(r)[None, :] < count[:, None]
        drop = (waiting & (tgt <= seqs[:, None])).sum(axis=1)  # the oldest `drop` go
        last = np.maximum(drop - 1, 0)
        m = np.arange(len(slots))
        hit = (drop > 0) & (tgt[m, last] == seqs)
        rows = self.p_row[slots[hit], places[m[hit], last[hit]]]
        self.p_head[slots] = (head + drop) % r
        self.p_count[slots] = count - drop
        return hit, rows

    def remember(self, slots: INTP, targets: I64, rows: F64, *, distinct: bool) -> None:
        """Remember `rows` (M, width, 7) aimed at `targets` for `slots`: appended after the
        newest target, or in its place when it is the same target (served again)."""
        if not distinct:  # a slot twice: one at a time, in order
            for s, t, row in zip(slots.tolist(), targets.tolist(), rows, strict=True):
                self._remember_one(s, t, row)
            return
        while True:
            count = self.p_count[slots]
            head = self.p_head[slots]
            tail = (head + count - 1) % self.ring
            newest = np.where(count > 0, self.p_tgt[slots, tail], np.iinfo(np.int64).min)
            append = targets > newest
            same = targets == newest
            if (append & (count >= self.ring)).any():
                self._grow_ring()
                continue
            break
        fast = append | same
        every = bool(fast.all())
        at = slice(None) if every else fast
        place = np.where(append, (head + count) % self.ring, tail)[at]
        self.p_tgt[slots[at], place] = targets[at]
        self.p_row[slots[at], place] = rows[at]
        self.p_count[slots[at]] = (count + append)[at]
        if every:
            return
        late = np.flatnonzero(~fast)  # below the newest target waiting: put in order
        for s, t, i in zip(slots[late].tolist(), targets[late].tolist(), late, strict=True):
            self._remember_one(s, t, rows[i])

    def _remember_one(self, s: int, t: int, row: F64) -> None:
        """One target, kept in increasing order (an earlier target than the newest waiting is
        put in its place among them)."""
        r, head, count = self.ring, int(self.p_head[s]), int(self.p_count[s])
        places = [(head + i) % r for i in range(count)]
        tgts = [int(self.p_tgt[s, p]) for p in places]
        if t in tgts:
            self.p_row[s, places[tgts.index(t)]] = row
            return
        if count >= r:
            self._grow_ring()
            self._remember_one(s, t, row)
            return
        rows = [self.p_row[s, p].copy() for p in places]
        at = sum(1 for q in tgts if q < t)
        tgts.insert(at, t)
        rows.insert(at, row)
        self.p_head[s], self.p_count[s] = 0, count + 1
        self.p_tgt[s, : count + 1] = tgts
        self.p_row[s, : count + 1] = np.stack(rows)
