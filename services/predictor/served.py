"""The service's own policy replayed offline: what `--predictors served` scores.

Each person's takes are streamed in order as one glove (a new take is a gap: the window starts
over, the selector keeps its recent errors and drops what it had aimed past the gap). At every
sample the selector first scores, in hindsight, what was aimed at it, then serves a prediction
from the full window; exactly the calls the service makes (`candidates_deg`, `Selector.serve`).
With a `GloveNormalizer` every sample is observed by it in order, and each window uses the
glove's map as it stood after its newest sample, as in the service.
"""

from __future__ import annotations

from collections import Counter

import numpy as np
import numpy.typing as npt

from services.predictor.data import WINDOW, TakeSet, window_positions
from services.predictor.engine import candidates_deg
from services.predictor.glove_norm import GloveNormalizer
from services.predictor.selector import CandidateBank, Selector
from shared.handmath import MinMaxNormalizer

F64 = npt.NDArray[np.float64]


def replay_take(
    sel: Selector,
    bank: CandidateBank,
    norm: MinMaxNormalizer,
    glove: str,
    angles: F64,
    k: int,
    w: int = WINDOW,
    glove_norm: GloveNormalizer | None = None,
) -> tuple[F64, list[str]]:
    """One continuous stream (degrees, continuous roll) as the service sees it: served hands
    (normalized) from every full window with a target inside the stream, and their names."""
    idx = window_positions(len(angles), k, w)
    out = np.empty((len(idx), angles.shape[1]))
    names: list[str] = []
    maps = None
    if glove_norm is not None:  # each window with the glove's map as it stood at its newest
        maps = glove_norm.replay(glove, angles, idx)
    if not len(idx):
        return out, names
    win = angles[idx[:, None] + np.arange(-w + 1, 1)[None, :]]
    cand = norm.transform(candidates_deg(bank, norm, win, k, maps))  # (C, N, 7)
    truth = norm.transform(angles)
    sel.reset_pending(glove)  # a new stream: the window starts over
    for p in range(w - 1, len(angles)):
        sel.observe(glove, p, truth[p])
        j = p - (w - 1)
        if j < len(idx):
            name, out[j] = sel.serve(glove, p, k, cand[:, j])
            names.append(name)
    return out, names


def replay_served(
    ts: TakeSet,
    norm: MinMaxNormalizer,
    bank: CandidateBank,
    k: int,
    selector: Selector | None = None,
    w: int = WINDOW,
    glove_norm: GloveNormalizer | None = None,
) -> tuple[F64, F64, Counter[str]]:
    """Served predictions and their targets (normalized, in window order), and how often each
    candidate (or a blend) was served."""
    sel = selector or Selector(bank.names)
    preds, ys = [], []
    served: Counter[str] = Counter()
    for take, a in zip(ts.takes, ts.angles, strict=True):
        out, names = replay_take(sel, bank, norm, take.user, a, k, w, glove_norm)
        if not names:
            continue
        served.update(names)
        preds.append(out)
        ys.append(norm.transform(a)[window_positions(len(a), k, w) + k])
    if not preds:
        return np.zeros((0, 7)), np.zeros((0, 7)), served
    return np.concatenate(preds), np.concatenate(ys), served
