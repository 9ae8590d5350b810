"""Train a model file from recordings (what `greentwin predictor train` runs)."""

from __future__ import annotations

import datetime as dt
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from services.predictor.data import (
    fit_normalizer,
    horizon_steps,
    load_takes,
    make_windows,
    phys_bounds_norm,
)
from services.predictor.evaluate import split_validation
from services.predictor.glove_norm import reference_for
from services.predictor.model import Kind, PredictorModel
from shared.recordings import SignFilter


def train_model(
    data: Sequence[Path | str],
    *,
    kind: Kind = "ddpg",
    signs: SignFilter = "all",
    horizons_ms: Sequence[int] = (20, 40, 60, 80, 100),
    steps: int = 50_000,
    keep_spins: bool = False,
    seed: int = 0,
    say: Callable[[str], None] = lambda s: None,
) -> PredictorModel:
    from services.predictor.policy import DDPGConfig, train_ddpg

    ts = load_takes(data, signs, keep_spins=keep_spins)
    if not ts.takes:
        raise ValueError("no takes to train on")
    norm = fit_normalizer(ts)
    horizons = sorted({horizon_steps(h) for h in horizons_ms})
    fit_users, val_users = split_validation(ts.users)
    train_w = {k: make_windows(ts.subset(fit_users), norm, k) for k in horizons}
    val_w = {k: make_windows(ts.subset(val_users), norm, k) for k in horizons}
    t0 = time.perf_counter()
    provenance = {
        "data": [str(p) for p in data],
        **ts.describe(),
        "sign_filter": signs,
        "fit_users": fit_users,
        "validation_users": val_users,
        "trained_at": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
    }
    model = train_ddpg(
        kind,
        train_w,
        val_w,
        norm,
        phys_bounds_norm(norm),
        DDPGConfig(steps=steps, seed=seed),
        provenance=provenance,
        progress=say,
    )
    model.provenance["train_seconds"] = round(time.perf_counter() - t0, 1)
    # the fit people's range, for per-glove normalization (glove_norm.py)
    model.provenance["glove_reference"] = reference_for(ts, fit_users).to_dict()
    return model
