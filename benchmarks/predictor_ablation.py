"""Does the reinforcement learning change anything? Pre-training only / DDPG steps only / both.

Trains the improved form ("ddpg", a correction on the ridge) on some people and scores it on
people it never saw (default: fit 001–012, validation 013–015, test 016–020, dynamic signs):

- `pretrain_only`: the supervised regression of the actor, no DDPG update (1 step, before
  `learning_starts`);
- `ddpg_only_final`: no pre-training (the actor starts at the ridge), the actor after the last
  DDPG step;
- `both_final`: pre-training, then DDPG, the actor after the last step;
- `both_kept`: what `greentwin predictor train` ships: the actor that scored best on the
  validation people during DDPG (`kept_step` says when; 0 = before any DDPG update).

    python benchmarks/predictor_ablation.py --data ../shared/data/asl_dataglove --steps 20000 \
        --out /tmp/pred/ablation

Writes `ablation.json` and each model under --out; prints one table (overall MSE, ×hold).
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from services.predictor.baselines import Hold
from services.predictor.data import fit_normalizer, load_takes, make_windows, phys_bounds_norm
from services.predictor.evaluate import split_validation
from services.predictor.policy import DDPGConfig, train_ddpg

VARIANTS = {
    "pretrain_only": {"steps": 1},
    "ddpg_only_final": {"pretrain_epochs": 0, "critic_pretrain_epochs": 0, "keep_best": False},
    "both_final": {"keep_best": False},
    "both_kept": {},
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("../shared/data/asl_dataglove"))
    ap.add_argument("--train-users", default=",".join(f"{i:03d}" for i in range(1, 16)))
    ap.add_argument("--test-users", default=",".join(f"{i:03d}" for i in range(16, 21)))
    ap.add_argument("--steps", type=int, default=20_000)
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--out", type=Path, default=Path("/tmp/pred/ablation"))
    ap.add_argument("--signs", default="dynamic", help="signs to train on (scored on dynamic)")
    ap.add_argument("--pretrain-epochs", type=int, default=DDPGConfig.pretrain_epochs)
    ap.add_argument("--pretrain-windows", type=int, default=DDPGConfig.pretrain_windows)
    args = ap.parse_args()
    torch.set_num_threads(1)
    overlap = sorted(set(args.train_users.split(",")) & set(args.test_users.split(",")))
    if overlap:
        ap.error(f"--test-users must be people the models never see; {overlap} are trained on")
    tr = [args.data / u for u in args.train_users.split(",")]
    te = [args.data / u for u in args.test_users.split(",")]
    train_ts, test_ts = load_takes(tr, args.signs), load_takes(te, "dynamic")
    norm = fit_normalizer(train_ts)
    fit_u, val_u = split_validation(train_ts.users)
    horizons = [1, 2, 3, 4, 5]
    tw = {k: make_windows(train_ts.subset(fit_u), norm, k) for k in horizons}
    vw = {k: make_windows(train_ts.subset(val_u), norm, k) for k in horizons}
    val_dyn = load_takes([args.data / u for u in val_u], "dynamic")
    vdw = {k: make_windows(val_dyn, norm, k) for k in horizons}
    sw = {k: make_windows(test_ts, norm, k) for k in horizons}
    hold = {k: float(np.mean((Hold().predict(sw[k].x, k) - sw[k].y) ** 2)) for k in horizons}
    rows: list[dict[str, object]] = []
    args.out.mkdir(parents=True, exist_ok=True)
    for name in args.variants.split(","):
        base = DDPGConfig(
            steps=args.steps,
            pretrain_epochs=args.pretrain_epochs,
            pretrain_windows=args.pretrain_windows,
        )
        cfg = replace(base, **VARIANTS[name])  # type: ignore[arg-type]
        t0 = time.perf_counter()
        model = train_ddpg("ddpg", tw, vw, norm, phys_bounds_norm(norm), cfg)
        secs = time.perf_counter() - t0
        model.provenance.update(
            {"fit_users": fit_u, "validation_users": val_u, "signs": args.signs, "variant": name}
        )
        model.save(args.out / f"{name}.pt")
        mse = {k: float(np.mean((model.predict(sw[k].x, k) - sw[k].y) ** 2)) for k in horizons}
        val = {k: float(np.mean((model.predict(vdw[k].x, k) - vdw[k].y) ** 2)) for k in horizons}
        row = {
            "variant": name,
            "steps": cfg.steps,
            "kept_step": model.provenance.get("kept_step"),
            "train_s": round(secs, 1),
            "signs": args.signs,
            "pretrain": [cfg.pretrain_epochs, cfg.pretrain_windows],
            "val_mse": {20 * k: v for k, v in val.items()},
            "mse": {20 * k: v for k, v in mse.items()},
            "vs_hold": {20 * k: v / hold[k] for k, v in mse.items()},
        }
        rows.append(row)
        print(json.dumps(row), flush=True)
    report = {
        "train_users": fit_u,
        "validation_users": val_u,
        "test_users": test_ts.users,
        "hold_mse": {20 * k: v for k, v in hold.items()},
        "rows": rows,
    }
    (args.out / "ablation.json").write_text(json.dumps(report, indent=1))
    print(f"{'variant':<18}{'kept':>7}{'20 ms':>11}{'×hold':>7}{'100 ms':>11}{'×hold':>7}{'s':>7}")
    for r in rows:
        m, v = r["mse"], r["vs_hold"]
        assert isinstance(m, dict) and isinstance(v, dict)
        print(
            f"{r['variant']!s:<18}{r['kept_step']!s:>7}{m[20]:>11.6f}{v[20]:>7.3f}"
            f"{m[100]:>11.6f}{v[100]:>7.3f}{r['train_s']!s:>7}"
        )


if __name__ == "__main__":
    main()
