"""The service's own policy replayed offline: what `--predictors served` scores.

Each person's takes are streamed in order as one glove (a new take is a gap: the window starts
over, the selector keeps its recent errors and drops what it had aimed past the gap). At every
sample the selector first scores, in hindsight, what was aimed at it, then serves a prediction
from the full window; exactly the calls the service makes (`candidates_deg`, `Selector.serve`).
"""

from __future__ import annotations

from collections import Counter

import numpy as np
import numpy.typing as npt

from services.predictor.data import WINDOW, TakeSet, window_positions
from services.predictor.engine import candidates_deg
from services.predictor.selector import CandidateBank, Selector
from shared.handmath import MinMaxNormalizer

F64 = npt.NDArray[np.float64]


def replay_served(
    ts: TakeSet,
    norm: MinMaxNormalizer,
    bank: CandidateBank,
    k: int,
    selector: Selector | None = None,
    w: int = WINDOW,
) -> tuple[F64, F64, Counter[str]]:
    """Served predictions and their targets (normalized, in window order), and how often each
    candidate was served."""
    sel = selector or Selector(bank.names, prior="learned")
    preds, ys = [], []
    served: Counter[str] = Counter()
    for take, a in zip(ts.takes, ts.angles, strict=True):
        idx = window_positions(len(a), k, w)
        if not len(idx):
            continue
        glove = take.user
        win = a[idx[:, None] + np.arange(-w + 1, 1)[None, :]]
        cand = norm.transform(candidates_deg(bank, norm, win, k))  # (C, N, 7)
        truth = norm.transform(a)
        sel.reset_pending(glove)
        out = np.empty((len(idx), a.shape[1]))
        for p in range(w - 1, len(a)):
            sel.observe(glove, p, truth[p])
            j = p - (w - 1)
            if j < len(idx):
                name, out[j] = sel.serve(glove, p, k, cand[:, j])
                served[name] += 1
        preds.append(out)
        ys.append(truth[idx + k])
    if not preds:
        return np.zeros((0, 7)), np.zeros((0, 7)), served
    return np.concatenate(preds), np.concatenate(ys), served
