"""One evaluation for every predictor: same people, same windows, same normalization.

The JSON this writes is an interface other tools read (issue 4):
`{"normalization": {"min": {J: x}, "max": {J: x}}, "results": [{"predictor", "horizon_ms", "n",
"mse": {"overall", J…}, "rmse_deg": {"overall", J…}}, …]}`. MSE is in the paper's normalized
units (min–max of the training people), RMSE in degrees; "overall" is the mean over the seven
joints of the MSE, and the root of the mean squared error over all seven for the RMSE.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from services.predictor.baselines import BASELINES, Arr, Predictor
from services.predictor.data import (
    TakeSet,
    Windows,
    fit_normalizer,
    horizon_steps,
    load_takes,
    make_windows,
    phys_bounds_norm,
)
from services.predictor.glove_norm import (
    GloveNormalizer,
    Reference,
    reference_for,
    reference_of,
)
from services.predictor.model import Kind, PredictorModel
from services.predictor.progress import Progress
from services.predictor.selector import bank_for_model
from services.predictor.served import replay_served
from shared.handmath import MinMaxNormalizer
from shared.recordings import SignFilter
from shared.schemas import JOINTS

log = logging.getLogger("greentwin.predictor.evaluate")
F64 = npt.NDArray[np.float64]
ALL_PREDICTORS = (
    "hold",
    "constant_velocity",
    "kalman",
    "linear",
    "mlp",
    "ddpg",
    "served",
    "ddpg_paper",
    "model",
    "served_norm",
)
DEFAULT_PREDICTORS = ALL_PREDICTORS[:7]
# With --model and no --train: only what needs no fitting (the file's model is "model").
MODEL_ONLY = ("hold", "constant_velocity", "model", "served")
SERVED = ("served", "served_norm")
PAPER_TABLE2 = {
    "overall": 0.014206,
    "thumb": 0.017617,
    "index": 0.015549,
    "middle": 0.009180,
    "ring": 0.010753,
    "little": 0.013323,
    "palm_x": 0.017937,
    "palm_y": 0.015083,
}
ROW_NAMES = {
    "overall": "Overall MSE",
    "thumb": "Thumb",
    "index": "Index Finger",
    "middle": "Middle Finger",
    "ring": "Ring Finger",
    "little": "Little Finger",
    "palm_x": "PalmX",
    "palm_y": "PalmY",
}


class DDPGPredictor:
    """The DDPG forms behind the common predictor interface (trains in `fit`)."""

    def __init__(self, kind: str, norm: MinMaxNormalizer, steps: int, seed: int = 0) -> None:
        self.name = kind
        self.kind = kind
        self.norm = norm
        self.steps = steps
        self.seed = seed
        self.model: Any = None
        self.say: Callable[[str], None] | None = None  # set: a progress bar while training

    def fit(self, train: Mapping[int, Windows], val: Mapping[int, Windows]) -> None:
        from services.predictor.policy import DDPGConfig, train_ddpg

        cfg = DDPGConfig(steps=self.steps, seed=self.seed)
        kind: Kind = "ddpg" if self.kind == "ddpg" else "ddpg_paper"
        bounds = phys_bounds_norm(self.norm)
        self.model = train_ddpg(kind, train, val, self.norm, bounds, cfg, progress=self.say)

    def predict(self, x: Arr, k: int) -> F64:
        out: F64 = self.model.predict(x, k)
        return out


class FilePredictor:
    """A saved model file scored as it is (`--model`): no training."""

    name = "model"

    def __init__(self, model: PredictorModel) -> None:
        self.model = model

    def fit(self, train: Mapping[int, Windows], val: Mapping[int, Windows]) -> None:
        return None

    def predict(self, x: Arr, k: int) -> F64:
        if k not in self.model.horizons:
            raise ValueError(
                f"the model has horizons {[20 * h for h in self.model.horizons]} ms, not {20 * k}"
            )
        return self.model.predict(x, k)


def describe_model(model: PredictorModel) -> str:
    """An honest name: the improved form's kept actor is usually the pre-trained one."""
    prov = model.provenance
    if model.kind == "direct":
        nets = f", ensemble of {len(model.actors)}" if len(model.actors) > 1 else ""
        base = model.options.get("base", "ridge")
        return f"{base} + supervised network onto every horizon (direct{nets}; no DDPG)"
    if model.kind != "ddpg":
        return f"{model.kind} (the paper's DDPG)"
    kept = prov.get("kept_step")
    if kept == 0 and prov.get("pretrained", True):
        return "ridge + supervised pre-trained actor (DDPG steps: none kept)"
    if not prov.get("pretrained", True):
        return f"ridge + DDPG-trained actor (no pre-training, kept step {kept})"
    return f"ridge + pre-trained actor, DDPG-tuned (kept step {kept})"


def make_predictor(name: str, norm: MinMaxNormalizer, steps: int, seed: int = 0) -> Predictor:
    if name in BASELINES:
        return BASELINES[name]()
    if name == "mlp":
        from services.predictor.supervised import MLP

        return MLP(seed=seed)
    if name in ("ddpg", "ddpg_paper"):
        return DDPGPredictor(name, norm, steps, seed)
    raise ValueError(f"unknown predictor {name!r} (known: {', '.join(ALL_PREDICTORS)})")


@dataclass
class ErrorSum:
    """Squared errors summed per joint: normalized and in degrees.

    The one measure of every prediction table (and of the experiment's same-instant error,
    `services/stack/same_instant.py`): MSE in normalized units per joint, "overall" the mean
    of the joints' MSE; RMSE in degrees per joint, "overall" the root of the mean squared
    error over all of them. `names` are the columns (the seven hand angles by default).
    """

    names: tuple[str, ...] = JOINTS
    n: int = 0
    se_norm: F64 = field(init=False)
    se_deg: F64 = field(init=False)

    def __post_init__(self) -> None:
        self.se_norm = np.zeros(len(self.names))
        self.se_deg = np.zeros(len(self.names))

    def add(self, pred: F64, y: Arr, norm: MinMaxNormalizer) -> None:
        """`pred` and `y` in `norm`'s normalized units, one row per prediction."""
        y64 = np.asarray(y, np.float64)
        self.n += len(y64)
        self.se_norm += ((pred - y64) ** 2).sum(axis=0)
        self.se_deg += ((norm.inverse(pred) - norm.inverse(y64)) ** 2).sum(axis=0)

    def summary(self) -> dict[str, Any]:
        n = max(self.n, 1)
        mse = self.se_norm / n
        msed = self.se_deg / n
        return {
            "n": self.n,
            "mse": {
                "overall": float(mse.mean()),
                **dict(zip(self.names, map(float, mse), strict=True)),
            },
            "rmse_deg": {
                "overall": float(np.sqrt(msed.mean())),
                **dict(zip(self.names, map(float, np.sqrt(msed)), strict=True)),
            },
        }

    def result(self, name: str, horizon_ms: int) -> dict[str, Any]:
        return {"predictor": name, "horizon_ms": horizon_ms, **self.summary()}


_Acc = ErrorSum


def split_validation(users: Sequence[str]) -> tuple[list[str], list[str]]:
    """About a fifth of the training people (at least one when there are two) for tuning."""
    users = sorted(users)
    n_val = len(users) // 5 if len(users) >= 5 else (1 if len(users) >= 2 else 0)
    return users[: len(users) - n_val], users[len(users) - n_val :]


def _one_fold(
    train_ts: TakeSet | None,
    test_ts: TakeSet,
    horizons: Sequence[int],
    names: Sequence[str],
    steps: int,
    accs: dict[tuple[str, int], _Acc],
    timing: dict[str, float],
    seed: int,
    say: Callable[[str], None],
    save_models: Path | None = None,
    model: PredictorModel | None = None,
    extra: dict[str, Any] | None = None,
) -> MinMaxNormalizer:
    """Fit on `train_ts` (if any), score on `test_ts`. With a model file, its normalization
    is used for everything (it is what the service uses)."""
    norm = model.normalizer if model is not None else fit_normalizer(_need(train_ts))
    train_w: dict[int, Windows] = {}
    val_w: dict[int, Windows] = {}
    fit_users: list[str] = []
    val_users: list[str] = []
    if train_ts is not None and train_ts.takes:
        fit_users, val_users = split_validation(train_ts.users)
        fit_ts, val_ts = train_ts.subset(fit_users), train_ts.subset(val_users)
        train_w = {k: make_windows(fit_ts, norm, k) for k in horizons}
        val_w = {k: make_windows(val_ts, norm, k) for k in horizons}
    test_w = {k: make_windows(test_ts, norm, k) for k in horizons}
    served_model = model
    bar = Progress(len(names) * len(horizons), "evaluate")
    for name in names:
        if name in SERVED:
            continue
        if name == "model":
            pred: Predictor = FilePredictor(_need_model(model))
        else:
            if not train_w and name not in MODEL_ONLY:
                raise ValueError(
                    f"{name} needs training people (--train); with --model alone "
                    f"only {', '.join(MODEL_ONLY)} can be scored"
                )
            pred = make_predictor(name, norm, steps, seed)
            if isinstance(pred, DDPGPredictor):
                pred.say = say
        t0 = time.perf_counter()
        pred.fit(train_w, val_w)
        timing[f"{name}.fit_s"] = timing.get(f"{name}.fit_s", 0.0) + time.perf_counter() - t0
        say(f"{name}: fitted in {time.perf_counter() - t0:.1f} s")
        if isinstance(pred, DDPGPredictor):
            if served_model is None and name == "ddpg":
                served_model = pred.model
            if extra is not None:
                extra.setdefault("labels", {})[name] = describe_model(pred.model)
        if save_models is not None and isinstance(pred, DDPGPredictor):
            pred.model.provenance.update(
                {"fit_users": fit_users, "validation_users": val_users, "signs": "see data"}
            )
            save_models.mkdir(parents=True, exist_ok=True)
            pred.model.save(save_models / f"{name}.pt")
            say(f"{name}: saved {save_models / f'{name}.pt'}")
        for k in horizons:
            bar.update(note=f"{name} {20 * k} ms")
            w = test_w[k]
            if not len(w):
                continue
            t1 = time.perf_counter()
            p = pred.predict(w.x, k)
            timing[f"{name}.predict_us_per_window"] = (time.perf_counter() - t1) / len(w) * 1e6
            accs.setdefault((name, k), _Acc()).add(p, w.y, norm)
    for name in (n for n in SERVED if n in names):
        bank = bank_for_model(served_model)
        ref = _glove_reference(served_model, train_ts, fit_users) if name == "served_norm" else None
        for k in horizons:
            bar.update(note=f"{name} {20 * k} ms")
            if served_model is not None and k not in served_model.horizons:
                raise ValueError(f"{name}: the model has no {20 * k} ms horizon")
            t1 = time.perf_counter()
            gn = GloveNormalizer(ref) if ref is not None else None
            p, y, counts = replay_served(test_ts, norm, bank, k, glove_norm=gn)
            timing[f"{name}.replay_s"] = (
                timing.get(f"{name}.replay_s", 0.0) + time.perf_counter() - t1
            )
            if len(y):
                accs.setdefault((name, k), _Acc()).add(p, y, norm)
            if extra is not None:
                share = extra.setdefault(name, {}).setdefault(str(20 * k), {})
                for c, n in counts.items():
                    share[c] = share.get(c, 0) + n
        if extra is not None:
            label = (
                "best recent of " + ", ".join(bank.names) + " per glove (the service's selector)"
            )
            if ref is not None:
                label += (
                    "; the learned candidates' input normalized per glove (its observed range "
                    f"mapped onto the training people's q{100 * ref.q[0]:.0f}–q"
                    f"{100 * ref.q[1]:.0f} of each finger)"
                )
            extra.setdefault("labels", {})[name] = label
    return norm


def _glove_reference(
    model: PredictorModel | None, train_ts: TakeSet | None, fit_users: Sequence[str]
) -> Reference:
    """served_norm's reference: the model file's, else the fit people's of this run."""
    if model is not None:
        got = reference_of(model.provenance)
        if got is not None:
            return got
    if train_ts is not None and fit_users:
        return reference_for(train_ts, fit_users)
    raise ValueError(
        "served_norm needs a model with a glove_reference (greentwin predictor reference) "
        "or --train people"
    )


def _need(ts: TakeSet | None) -> TakeSet:
    if ts is None or not ts.takes:
        raise ValueError("no training takes")
    return ts


def _need_model(model: PredictorModel | None) -> PredictorModel:
    if model is None:
        raise ValueError("predictor 'model' needs --model FILE")
    return model


def check_takes(ts: TakeSet, what: str, w: int = 20) -> None:
    """A take too short for one window and its target gives nothing to score: say so."""
    for t in ts.takes:
        if len(t) <= w:
            raise ValueError(
                f"{what} take {t.path} has {len(t)} sample{'s' if len(t) != 1 else ''}: a "
                f"prediction needs a full window of {w} samples and the true sample after it "
                f"(at least {w + 1} rows at 20 ms), so it cannot be scored"
            )


def evaluate(
    train: Sequence[Path | str],
    test: Sequence[Path | str],
    *,
    signs: SignFilter = "dynamic",
    horizons_ms: Sequence[int] = (20, 40, 60, 80, 100),
    predictors: Sequence[str] | None = None,
    steps: int = 50_000,
    cv: int = 0,
    keep_spins: bool = False,
    seed: int = 0,
    say: Callable[[str], None] = lambda s: None,
    save_models: Path | None = None,
    model_path: Path | None = None,
) -> dict[str, Any]:
    """Train on `train`, score on `test` (or leave-people-out with `cv` folds over `train`);
    with `model_path`, score that saved model (no training needed)."""
    model = _load_model(model_path) if model_path is not None else None
    if predictors is None:
        predictors = DEFAULT_PREDICTORS if train else MODEL_ONLY
    for name in predictors:
        if name not in ALL_PREDICTORS:
            raise ValueError(f"unknown predictor {name!r} (known: {', '.join(ALL_PREDICTORS)})")
    if model is None and not train:
        raise ValueError("give --train people to fit on, or --model FILE to score")
    for p in [*train, *test]:
        if not Path(p).exists():
            raise ValueError(f"no such file or folder: {p}")
    horizons = sorted({horizon_steps(h) for h in horizons_ms})
    train_ts = load_takes(train, signs, keep_spins=keep_spins) if train else None
    if train and (train_ts is None or not train_ts.takes):
        raise ValueError(f"no training takes ({signs} signs) under {', '.join(map(str, train))}")
    if train_ts is not None:
        check_takes(train_ts, "training")
    accs: dict[tuple[str, int], _Acc] = {}
    timing: dict[str, float] = {}
    folds: list[dict[str, Any]] = []
    extra: dict[str, Any] = {}
    if cv:
        train_ts = _need(train_ts)
        users = train_ts.users
        if cv < 2 or cv > len(users):
            raise ValueError(f"--cv needs 2..{len(users)} folds")
        groups = [users[i::cv] for i in range(cv)]
        for i, held in enumerate(groups):
            say(f"fold {i + 1}/{cv}: testing on {','.join(held)}")
            rest = [u for u in users if u not in held]
            _one_fold(
                train_ts.subset(rest), train_ts.subset(held), horizons, predictors,
                steps, accs, timing, seed, say, model=model, extra=extra,
            )  # fmt: skip
            folds.append({"test_users": held})
        norm = model.normalizer if model is not None else fit_normalizer(train_ts)
        test_desc: dict[str, Any] = {"cross_validation": cv, "folds": folds}
    else:
        test_ts = load_takes(test, signs, keep_spins=keep_spins)
        if not test_ts.takes:
            raise ValueError(f"no test takes ({signs} signs) under {', '.join(map(str, test))}")
        check_takes(test_ts, "test")
        if train_ts is not None:
            overlap = set(train_ts.users) & set(test_ts.users)
            if overlap and any(Path(p).resolve() in _resolved(test) for p in train):
                say(f"warning: the same files train and test (people {sorted(overlap)})")
        if model is not None:
            seen = set(people_seen(model)) & set(test_ts.users)
            if seen:
                say(f"warning: the model saw test people {sorted(seen)}: in-sample numbers")
        norm = _one_fold(
            train_ts, test_ts, horizons, predictors, steps, accs, timing, seed, say,
            save_models, model=model, extra=extra,
        )  # fmt: skip
        test_desc = test_ts.describe()
    results = [
        accs[(name, k)].result(name, 20 * k)
        for k in horizons
        for name in predictors
        if (name, k) in accs
    ]
    labels: dict[str, str] = extra.get("labels", {})
    if model is not None:
        labels["model"] = f"{model_path}: {describe_model(model)}"
    out: dict[str, Any] = {
        "normalization": norm.to_dict(),
        "results": results,
        "labels": labels,
        "data": {
            "signs": signs,
            "train": train_ts.describe() if train_ts is not None else None,
            "test": test_desc,
        },
        "timing": {k: round(v, 3) for k, v in timing.items()},
    }
    if "served" in extra:
        out["served_counts"] = extra["served"]
    if "served_norm" in extra:
        out["served_norm_counts"] = extra["served_norm"]
    if model is not None:
        out["model"] = {
            "path": str(model_path),
            "kind": model.kind,
            "people_seen": people_seen(model),
            "kept_step": model.provenance.get("kept_step"),
        }
    return out


def people_seen(model: PredictorModel) -> list[str]:
    prov = model.provenance
    users = prov.get("users") or [*prov.get("fit_users", []), *prov.get("validation_users", [])]
    return sorted(str(u) for u in users)


def _load_model(path: Path) -> PredictorModel:
    if not Path(path).is_file():
        raise ValueError(f"no such model file: {path}")
    try:
        return PredictorModel.load(Path(path))
    except Exception as exc:  # a torch or format error: say which file
        raise ValueError(f"{path}: not a predictor model file ({exc})") from None


def _resolved(paths: Iterable[Path | str]) -> set[Path]:
    return {Path(p).resolve() for p in paths}


def table2(report: Mapping[str, Any]) -> str:
    """The paper's Table 2 layout per horizon: MSE per joint (normalized), then RMSE in degrees."""
    by_h: dict[int, list[Mapping[str, Any]]] = {}
    for r in report["results"]:
        by_h.setdefault(int(r["horizon_ms"]), []).append(r)
    lines: list[str] = []
    shown_legend = False
    for h in sorted(by_h):
        rows = by_h[h]
        names = [r["predictor"] for r in rows]
        paper = h == 20
        head = f"{'Metric':<14}" + "".join(f"{n:>18}" for n in names)
        head += f"{'paper (DDPG)':>14}" if paper else ""
        lines.append(f"Table 2 — horizon {h} ms (n = {rows[0]['n']}), MSE (normalized)")
        for name, label in report.get("labels", {}).items():
            if name in names:
                lines.append(f"  {name}: {label}")
        lines.append(head)
        for key, label in ROW_NAMES.items():
            line = f"{label:<14}" + "".join(f"{r['mse'][key]:>18.6f}" for r in rows)
            line += f"{PAPER_TABLE2[key]:>14.6f}" if paper else ""
            lines.append(line)
        lines.append(
            f"{'RMSE overall°':<14}" + "".join(f"{r['rmse_deg']['overall']:>18.3f}" for r in rows)
        )
        hold = next((r for r in rows if r["predictor"] == "hold"), None)
        if hold is not None and hold["mse"]["overall"] > 0:
            h_mse, h_rmse = hold["mse"]["overall"], hold["rmse_deg"]["overall"]
            lines.append(
                f"{'MSE vs hold':<14}"
                + "".join(f"{vs_hold(r['mse']['overall'], h_mse):>18}" for r in rows)
            )
            lines.append(
                f"{'RMSE° vs hold':<14}"
                + "".join(f"{vs_hold(r['rmse_deg']['overall'], h_rmse):>18}" for r in rows)
            )
            shown_legend = True
        lines.append("")
    if shown_legend:
        lines.append(VS_HOLD_LEGEND)
    return "\n".join(lines)


VS_HOLD_LEGEND = (
    "vs hold: 'below' = lower (better) than holding the last sample, 'worse' = higher.\n"
    "MSE vs hold: the overall normalized MSE (mean over the 7 joints, each in units of its range:"
    " the paper's measure; a finger's 45° weighs more than the palm's ±180°).\n"
    "RMSE° vs hold: the RMSE in degrees over the 7 joints (unweighted: the palm weighs most)."
    " The two can disagree."
)


def vs_hold(value: float, hold: float) -> str:
    """'32.0 % below' / '65.8 % worse' / 'same' — a predictor's figure against hold's."""
    if hold <= 0:
        return "–"
    change = value / hold - 1.0
    if abs(change) < 0.0005:
        return "same"
    return f"{100 * abs(change):.1f} % {'below' if change < 0 else 'worse'}"
