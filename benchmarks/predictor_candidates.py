"""What serving costs with the selector: every candidate, scored and chosen, per glove sample.

The service's path for one batch of N gloves (one sample each): the hindsight scoring of the
sample (`Selector.observe`, per glove), every candidate at once (`candidates_deg`: hold, CV,
Kalman, ridge, the learned model), the normalization, and the choice (`Selector.serve`, per
glove). Goal: ≤ 50 µs per glove per sample, batched.

    python benchmarks/predictor_candidates.py --repeat 300 --batches 1,10,100
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from services.predictor.engine import candidates_deg
from services.predictor.model import PredictorModel
from services.predictor.selector import Selector, bank_for_model

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", type=Path, default=ROOT / "services/predictor/models/default.pt")
    ap.add_argument("--repeat", type=int, default=300)
    ap.add_argument("--batches", default="1,10,100")
    ap.add_argument("--horizon-ms", type=int, default=20)
    ap.add_argument(
        "--selector",
        choices=("default", "earlier"),
        default="default",
        help="earlier: pooled over the joints, no combination, half-life 25 (before issue 17)",
    )
    args = ap.parse_args()
    options = (
        {"per_joint": False, "combine": False, "halflife": 25.0}
        if args.selector == "earlier"
        else {}
    )
    torch.set_num_threads(1)
    model = PredictorModel.load(args.model)
    bank = bank_for_model(model)
    norm = model.normalizer
    k = args.horizon_ms // 20
    rng = np.random.default_rng(0)
    print(
        f"model {args.model.name}, candidates {', '.join(bank.names)}, horizon {20 * k} ms, "
        f"selector {args.selector}"
    )
    print(f"{'gloves':>7}{'p50 µs/batch':>14}{'p99 µs/batch':>14}{'p50 µs/glove':>14}"
          f"{'p99 µs/glove':>14}")  # fmt: skip
    for n in (int(b) for b in args.batches.split(",")):
        sel = Selector(bank.names, **options)
        gloves = [f"g{i}" for i in range(n)]
        walk = np.cumsum(rng.normal(0, 1.0, (args.repeat + 40, n, 7)), axis=0) + 20.0
        times = []
        for step in range(20, args.repeat + 20):
            wins = np.transpose(walk[step - 19 : step + 1], (1, 0, 2))  # (n, 20, 7)
            t0 = time.perf_counter()
            truth = norm.transform(wins[:, -1])
            sel.observe_batch(gloves, [step] * n, truth)
            cands = norm.transform(candidates_deg(bank, norm, wins, k))
            _, hands = sel.serve_batch(gloves, [step] * n, k, cands)
            norm.inverse(hands)
            times.append((time.perf_counter() - t0) * 1e6)
        t = np.asarray(times[20:])
        p50, p99 = np.percentile(t, 50), np.percentile(t, 99)
        print(f"{n:>7}{p50:>14.1f}{p99:>14.1f}{p50 / n:>14.2f}{p99 / n:>14.2f}")


if __name__ == "__main__":
    main()
