"""Training of the `direct` kind: a supervised network onto every horizon at once.

No reinforcement learning: plain mean squared error, Adam, early stopping on the validation
people. The network maps the standardized window features (the window relative to its
newest sample, that sample, the first differences, the ridge's change at every horizon;
`model.direct_features`) to a correction of the ridge (or of hold) at every horizon, each
(horizon, joint) output in units of the ridge's residual spread there. The loss weighs each
horizon by the inverse of its residual variance (mean over the joints), so 20 ms counts as
much as 100 ms in "× hold" terms while the joints keep the evaluation's weighting (each
joint's MSE in normalized units); the validation score that keeps the best epoch is the mean
over the horizons of MSE ÷ hold's MSE on the validation people.

Windows: every full window of a take with at least its next sample inside the take; the
targets a take does not reach (near its end, for the longer horizons) are masked out of the
loss. Takes are never joined.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import torch
from torch import nn

from services.predictor.baselines import Linear
from services.predictor.data import (
    ROLL,
    WINDOW,
    TakeSet,
    Windows,
    make_windows,
    turns_to_centre,
)
from services.predictor.model import PredictorModel, ResidualParts, direct_features, mlp
from services.predictor.progress import Progress
from shared.handmath import MinMaxNormalizer
from shared.recordings import SignFilter

F64 = npt.NDArray[np.float64]
F32 = npt.NDArray[np.float32]


@dataclass(frozen=True)
class DirectConfig:
    hidden: tuple[int, ...] = (256, 128)
    epochs: int = 30
    patience: int = 4  # epochs without a better validation score before stopping
    lr: float = 1e-3
    lr_decay: float = 0.85  # per epoch
    batch: int = 512
    weight_decay: float = 0.0
    max_windows: int = 0  # 0: every training window; else a random subset of this many
    diffs: bool = True  # first differences as extra input features
    absolute: str = "all"  # the newest angles as inputs: "all", "palm" (not the fingers), "none"
    base: str = "ridge"  # what the correction is added to: "ridge" or "hold"
    # amplitude augmentation: each training window's motion (relative to its newest
    # sample) and its targets' change scaled by one factor in [1 − a, 1 + a]
    augment: float = 0.0
    ridge_signs: SignFilter = "all"  # the ridge base's training signs (of the fit people)
    static_weight: float = 1.0  # loss weight of the windows of static signs
    equal_joints: bool = False  # each (horizon, joint) output weighs the same in the loss
    dropout: float = 0.0  # on the hidden layers, while training only
    nets: int = 1  # an ensemble: this many networks (other seeds), their outputs averaged
    # the ensemble's members' training windows in turn: "all" (weighted as above) or
    # "dynamic" (only the dynamic signs' windows); empty: every member "all"
    member_signs: tuple[str, ...] = ()
    seed: int = 0


@dataclass(frozen=True)
class MultiWindows:
    """Normalized windows (N, w, 7), targets at every horizon (N, K, 7) and their mask."""

    x: F32
    y: F32
    mask: npt.NDArray[np.bool_]

    def __len__(self) -> int:
        return int(self.x.shape[0])

    def at(self, i: int) -> Windows:
        """The windows with a target at horizon index i (as `make_windows` makes them)."""
        m = self.mask[:, i]
        n = int(m.sum())
        return Windows(self.x[m], self.y[m, i], np.zeros(n, np.int64), ("",) * n)


def multi_windows(
    ts: TakeSet, norm: MinMaxNormalizer, horizons: Sequence[int], w: int = WINDOW
) -> MultiWindows:
    """Every window of every take with its targets at each horizon, recentred by its newest
    roll like `data.windows_deg`; a target past the take's end is masked."""
    ks = np.asarray(horizons, np.int64)
    xs, ys, ms = [], [], []
    for a in ts.angles:
        n = len(a)
        idx = np.arange(w - 1, n - int(ks.min()), dtype=np.int64)
        if not len(idx):
            continue
        win = a[idx[:, None] + np.arange(-w + 1, 1)[None, :]].copy()
        tgt_i = idx[:, None] + ks[None, :]
        mask = tgt_i < n
        tgt = a[np.minimum(tgt_i, n - 1)].copy()  # (N, K, 7)
        shift = turns_to_centre(win[:, -1, ROLL])
        win[:, :, ROLL] += shift[:, None]
        tgt[:, :, ROLL] += shift[:, None]
        xs.append(norm.transform(win).astype(np.float32))
        ys.append(norm.transform(tgt).astype(np.float32))
        ms.append(mask)
    if not xs:
        k = len(ks)
        return MultiWindows(
            np.zeros((0, w, 7), np.float32), np.zeros((0, k, 7), np.float32), np.zeros((0, k), bool)
        )
    return MultiWindows(np.concatenate(xs), np.concatenate(ys), np.concatenate(ms))


def only_signs(ts: TakeSet, signs: SignFilter) -> TakeSet:
    if signs == "all":
        return ts
    pairs = [(t, a) for t, a in zip(ts.takes, ts.angles, strict=True) if t.sign_type == signs]
    return TakeSet(tuple(p[0] for p in pairs), tuple(p[1] for p in pairs), 0)


def hold_scores(val: Mapping[int, Windows]) -> dict[int, float]:
    return {k: float(np.mean((w.x[:, -1, :] - w.y) ** 2)) for k, w in val.items() if len(w)}


def val_score(model: PredictorModel, val: Mapping[int, Windows], hold: Mapping[int, float]) -> F64:
    """Per horizon: the model's MSE on the validation windows ÷ hold's."""
    out = [
        float(np.mean((model.predict(val[k].x, k) - val[k].y) ** 2)) / hold[k]
        for k in model.horizons
        if k in hold
    ]
    return np.asarray(out, np.float64)


def train_direct(
    train_ts: TakeSet,
    val_ts: TakeSet,
    norm: MinMaxNormalizer,
    bounds: tuple[F64, F64],
    horizons: Sequence[int],
    cfg: DirectConfig,
    *,
    provenance: dict[str, Any] | None = None,
    progress: Callable[[str], None] | None = None,
) -> PredictorModel:
    """Fit the ridge base, then the network, on `train_ts`; keep the epoch best on `val_ts`."""
    t0 = time.perf_counter()
    say = progress or (lambda s: None)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    ks = tuple(sorted(horizons))
    dyn = multi_windows(only_signs(train_ts, "dynamic"), norm, ks)
    rest = multi_windows(only_signs(train_ts, "static"), norm, ks)
    tr = MultiWindows(
        np.concatenate([dyn.x, rest.x]),
        np.concatenate([dyn.y, rest.y]),
        np.concatenate([dyn.mask, rest.mask]),
    )
    wwin = np.concatenate([np.ones(len(dyn)), np.full(len(rest), cfg.static_weight)])
    static = np.concatenate([np.zeros(len(dyn), bool), np.ones(len(rest), bool)])
    del dyn, rest
    if cfg.max_windows and len(tr) > cfg.max_windows:
        keep = np.sort(rng.permutation(len(tr))[: cfg.max_windows])
        tr = MultiWindows(tr.x[keep], tr.y[keep], tr.mask[keep])
        wwin, static = wwin[keep], static[keep]
    val = {k: make_windows(val_ts, norm, k) for k in ks}
    hold = hold_scores(val)
    say(f"direct: {len(tr)} training windows, {sum(map(len, val.values()))} validation")

    # the ridge base (form and α per horizon chosen on the validation people)
    ridge_tr = tr if cfg.ridge_signs == "all" else multi_windows(
        only_signs(train_ts, cfg.ridge_signs), norm, ks
    )  # fmt: skip
    lin = Linear()
    lin.fit({k: ridge_tr.at(i) for i, k in enumerate(ks)}, val)
    del ridge_tr
    coef = {k: lin.coef[k] for k in ks}
    probe = ResidualParts(coef, np.zeros(1), np.ones(1), np.ones(7))
    feats, delta = direct_features(tr.x, probe, ks, diffs=cfg.diffs, absolute=cfg.absolute)
    base = tr.x[None, :, -1, :].astype(np.float64)
    if cfg.base == "ridge":
        base = base + delta
    resid = tr.y.transpose(1, 0, 2) - base  # (K, N, 7)
    m = tr.mask.T[:, :, None]
    scale_k = {
        k: np.maximum(np.sqrt((resid[i] ** 2 * m[i]).sum(0) / m[i].sum()), 1e-4)
        for i, k in enumerate(ks)
    }
    mean, sd = feats.mean(0), feats.std(0)
    parts = ResidualParts(
        coef=coef,
        feat_mean=mean,
        feat_std=np.where(sd > 1e-9, sd, 1.0),
        scale=scale_k[ks[-1]],
        scale_k=scale_k,
    )
    feats = (feats - parts.feat_mean) / parts.feat_std
    scale = np.stack([scale_k[k] for k in ks])  # (K, 7)
    target = (resid / scale[:, None, :]).transpose(1, 0, 2)  # (N, K, 7)
    # loss weight per (horizon, joint): the normalized MSE, each horizon ÷ its mean variance
    lw = scale**2 / np.mean(scale**2, axis=1, keepdims=True)
    if cfg.equal_joints:
        lw = np.ones_like(lw)
    del delta, resid, base

    ft = torch.as_tensor(feats, dtype=torch.float32)
    yt = torch.as_tensor(np.nan_to_num(target), dtype=torch.float32)
    mt = torch.as_tensor(tr.mask[:, :, None] * lw[None] * wwin[:, None, None], dtype=torch.float32)
    del feats, target
    aug = _Augment(tr, parts, ks, cfg) if cfg.augment > 0 else None
    options = {"diffs": cfg.diffs, "base": cfg.base, "absolute": cfg.absolute}
    nets: dict[int, nn.Sequential] = {}
    history: list[list[list[float]]] = []
    kept: list[int] = []
    for i in range(cfg.nets):
        torch.manual_seed(cfg.seed + i)
        net = mlp([ft.shape[1], *cfg.hidden, len(ks) * 7], tanh_out=False)
        one = PredictorModel(
            "direct", norm, WINDOW, ks, tuple([1.0 / 7] * 7), bounds, {0: net},
            residual=parts, name="direct", options=options,
        )  # fmt: skip
        label = f"direct {i + 1}/{cfg.nets}" if cfg.nets > 1 else "direct"
        signs = cfg.member_signs[i % len(cfg.member_signs)] if cfg.member_signs else "all"
        rows = torch.as_tensor(
            np.flatnonzero(~static) if signs == "dynamic" else np.arange(len(ft))
        )
        hist, epoch = _fit_one(
            one, net, (ft, yt, mt, rows), val, hold, cfg, aug, rng, label, progress
        )
        nets[i] = net
        history.append(hist)
        kept.append(epoch)
    model = PredictorModel(
        "direct", norm, WINDOW, ks, tuple([1.0 / 7] * 7), bounds, nets,
        residual=parts, name="direct", options=options,
    )  # fmt: skip
    final = val_score(model, val, hold)
    prov: dict[str, Any] = dict(provenance or {})
    prov.update(
        {
            "config": {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(cfg).items()},
            "training_windows": len(tr),
            "validation_x_hold": [round(float(v), 4) for v in final],
            "validation_history": history if cfg.nets > 1 else history[0],
            "kept_epoch": kept if cfg.nets > 1 else kept[0],
            "ridge_alpha": {str(k): a for k, a in lin.alpha.items()},
            "ridge_form": {str(k): f for k, f in lin.form.items()},
            "train_seconds": round(time.perf_counter() - t0, 1),
        }
    )
    model.provenance = prov
    say(
        f"direct: kept epoch {kept}, validation × hold "
        + "/".join(f"{v:.3f}" for v in final)
        + f" ({time.perf_counter() - t0:.0f} s)"
    )
    return model


def _fit_one(
    model: PredictorModel,
    net: nn.Sequential,
    data: tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor],
    val: Mapping[int, Windows],
    hold: Mapping[int, float],
    cfg: DirectConfig,
    aug: _Augment | None,
    rng: np.random.Generator,
    label: str,
    progress: Callable[[str], None] | None,
) -> tuple[list[list[float]], int]:
    """One network: Adam on the masked, weighted MSE; the epoch best on validation kept."""
    say = progress or (lambda s: None)
    ft, yt, mt, rows = data  # features, targets, loss weights; the rows this net trains on
    k = yt.shape[1]
    train_net = _with_dropout(net, cfg.dropout) if cfg.dropout > 0 else net
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.ExponentialLR(opt, gamma=cfg.lr_decay)
    net.eval()
    first = val_score(model, val, hold)
    history: list[list[float]] = [[0, round(float(first.mean()), 6)]]
    best, best_state, best_epoch, bad = float(first.mean()), None, 0, 0
    bar = Progress(cfg.epochs, label) if progress else None
    for epoch in range(1, cfg.epochs + 1):
        train_net.train()
        perm = rows[torch.randperm(len(rows))]
        total = 0.0
        for b in range(0, len(perm), cfg.batch):
            j = perm[b : b + cfg.batch]
            xb, yb = (ft[j], yt[j]) if aug is None else aug.batch(j.numpy(), rng)
            out = train_net(xb).view(len(j), k, 7)
            loss = (((out - yb) ** 2) * mt[j]).sum() / mt[j].sum()
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(j)
        sched.step()
        train_net.eval()
        score = val_score(model, val, hold)
        history.append([epoch, round(float(score.mean()), 6)])
        note = f"loss {total / len(perm):.4f}, val ×hold {score.mean():.4f} " + "/".join(
            f"{s:.3f}" for s in score
        )
        if bar is not None and bar.tty:  # a bar on a terminal, a line per epoch otherwise
            bar.update(note=f"val ×hold {score.mean():.4f}")
        else:
            say(f"{label} epoch {epoch}: {note}")
        if score.mean() < best:
            best, best_epoch, bad = float(score.mean()), epoch, 0
            best_state = {n: p.detach().clone() for n, p in net.state_dict().items()}
        else:
            bad += 1
            if bad >= cfg.patience:
                break
    if best_state is not None:
        net.load_state_dict(best_state)
    net.eval()
    return history, best_epoch


def _with_dropout(net: nn.Sequential, p: float) -> nn.Sequential:
    """The same layers (shared parameters) with dropout after each hidden activation."""
    layers: list[nn.Module] = []
    for layer in net:
        layers.append(layer)
        if isinstance(layer, nn.ReLU):
            layers.append(nn.Dropout(p))
    return nn.Sequential(*layers)


class _Augment:
    """Amplitude augmentation: the window's motion (relative to its newest sample) and the
    targets' change scaled by one random factor per window; features rebuilt per batch."""

    def __init__(
        self, tr: MultiWindows, parts: ResidualParts, ks: Sequence[int], cfg: DirectConfig
    ) -> None:
        self.tr, self.parts, self.ks, self.cfg = tr, parts, tuple(ks), cfg
        self.scale = np.stack([parts.scale_k[k] for k in ks])

    def batch(self, j: npt.NDArray[np.int64], rng: np.random.Generator) -> tuple[torch.Tensor, ...]:
        x = self.tr.x[j].astype(np.float64)
        y = self.tr.y[j].astype(np.float64)
        last = x[:, -1:, :]
        s = 1.0 + self.cfg.augment * rng.uniform(-1.0, 1.0, size=(len(j), 1, 1))
        x = last + s * (x - last)
        y = last + s * (y - last)
        feats, delta = direct_features(
            x, self.parts, self.ks, diffs=self.cfg.diffs, absolute=self.cfg.absolute
        )
        base = x[None, :, -1, :] + (delta if self.cfg.base == "ridge" else 0.0)
        t = (y.transpose(1, 0, 2) - base) / self.scale[:, None, :]
        return (
            torch.as_tensor(feats, dtype=torch.float32),
            torch.as_tensor(np.nan_to_num(t.transpose(1, 0, 2)), dtype=torch.float32),
        )
