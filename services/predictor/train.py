"""Train a model file from recordings (what `greentwin predictor train` runs)."""

from __future__ import annotations

import datetime as dt
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from services.predictor.data import (
    TakeSet,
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

if TYPE_CHECKING:
    from services.predictor.direct import DirectConfig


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
    direct: DirectConfig | None = None,
    val_signs: SignFilter | None = None,
) -> PredictorModel:
    """`kind` ddpg / ddpg_paper: `steps` DDPG steps; `direct`: the supervised network of
    `services/predictor/direct.py` with `direct`'s settings (`steps` unused), validated on
    the validation people's takes of `val_signs` (default: `signs`)."""
    ts = load_takes(data, signs, keep_spins=keep_spins)
    if not ts.takes:
        raise ValueError("no takes to train on")
    horizons = sorted({horizon_steps(h) for h in horizons_ms})
    fit_users, val_users = split_validation(ts.users)
    t0 = time.perf_counter()
    provenance = {
        "data": [str(p) for p in data],
        **ts.describe(),
        "sign_filter": signs,
        "fit_users": fit_users,
        "validation_users": val_users,
        "trained_at": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
    }
    if kind == "direct":
        model = _train_direct(ts, fit_users, val_users, horizons, direct, val_signs, seed, say)
        model.provenance = {**provenance, **model.provenance}
        model.provenance["validation_signs"] = val_signs or signs
    else:
        model = _train_ddpg(kind, ts, fit_users, val_users, horizons, steps, seed, provenance, say)
    model.provenance["train_seconds"] = round(time.perf_counter() - t0, 1)
    # the fit people's range, for per-glove normalization (glove_norm.py)
    model.provenance["glove_reference"] = reference_for(ts, fit_users).to_dict()
    return model


def _train_direct(
    ts: TakeSet,
    fit_users: list[str],
    val_users: list[str],
    horizons: list[int],
    cfg: DirectConfig | None,
    val_signs: SignFilter | None,
    seed: int,
    say: Callable[[str], None],
) -> PredictorModel:
    from services.predictor.direct import DirectConfig, only_signs, train_direct

    norm = fit_normalizer(ts)
    val_ts = ts.subset(val_users)
    if val_signs is not None:
        val_ts = only_signs(val_ts, val_signs)
    return train_direct(
        ts.subset(fit_users),
        val_ts,
        norm,
        phys_bounds_norm(norm),
        horizons,
        cfg or DirectConfig(seed=seed),
        progress=say,
    )


def _train_ddpg(
    kind: Kind,
    ts: TakeSet,
    fit_users: list[str],
    val_users: list[str],
    horizons: list[int],
    steps: int,
    seed: int,
    provenance: dict[str, object],
    say: Callable[[str], None],
) -> PredictorModel:
    from services.predictor.policy import DDPGConfig, train_ddpg

    norm = fit_normalizer(ts)
    train_w = {k: make_windows(ts.subset(fit_users), norm, k) for k in horizons}
    val_w = {k: make_windows(ts.subset(val_users), norm, k) for k in horizons}
    return train_ddpg(
        kind,
        train_w,
        val_w,
        norm,
        phys_bounds_norm(norm),
        DDPGConfig(steps=steps, seed=seed),
        provenance=provenance,
        progress=say,
    )
