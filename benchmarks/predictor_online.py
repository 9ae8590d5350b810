"""Online adaptation on people the model never saw: error over time, adapted vs frozen.

    .venv/bin/python benchmarks/predictor_online.py --model M.pt --data PATH... [--horizon-ms 100]

M must not have seen the people of --data (e.g. the model `greentwin predictor evaluate
--save-models DIR` trained on the training people). Every take of --data is streamed in order
as the service would see it (a new window per take: takes are never joined), the adapter runs
as in the service (16 DDPG steps every 64 new transitions), and the frozen copy predicts the
same windows. Prints the normalized MSE per block of predictions.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from services.predictor.data import ROLL, horizon_steps, load_takes, wrap_deg
from services.predictor.engine import predict_deg
from services.predictor.evaluate import people_seen
from services.predictor.model import PredictorModel
from services.predictor.online import OnlineAdapter
from services.predictor.settings import PredictorSettings
from services.predictor.window import GloveWindow


def nmse(model: PredictorModel, pred: np.ndarray, truth: np.ndarray) -> float:
    """Normalized MSE of a published prediction (roll wrapped to ±180°) against the truth, the
    roll compared as the smallest angle between them."""
    t = truth.copy()
    t[ROLL] = pred[ROLL] + wrap_deg(truth[ROLL] - pred[ROLL])
    d = model.normalizer.transform(pred) - model.normalizer.transform(t)
    return float(np.mean(d**2))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", type=Path, required=True)
    ap.add_argument("--data", type=Path, nargs="+", required=True)
    ap.add_argument("--signs", default="dynamic")
    ap.add_argument("--horizon-ms", type=float, default=100.0)
    ap.add_argument("--blocks", type=int, default=8)
    ap.add_argument("--no-guard", action="store_true", help="publish every update")
    args = ap.parse_args()
    torch.set_num_threads(1)
    adapted, frozen = PredictorModel.load(args.model), PredictorModel.load(args.model)
    online = OnlineAdapter(
        adapted,
        PredictorSettings(model=args.model, online=True, online_guard=not args.no_guard),
        "bench-online",
    )
    k = horizon_steps(args.horizon_ms)
    ts = load_takes(args.data, args.signs)  # type: ignore[arg-type]
    seen = sorted(set(people_seen(frozen)) & set(ts.users))
    print(f"model {args.model} saw {people_seen(frozen) or 'no people it names'}")
    if seen:
        print(f"WARNING: in-sample — the model saw {seen}: these numbers are optimistic")
    err_a, err_f = [], []
    t0 = time.perf_counter()
    seq = 0
    for angles in ts.angles:
        win = GloveWindow()
        seq += 1000  # a new session per take: the window starts over
        pending: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        for i, hand in enumerate(angles):
            s = seq + i
            win.push(s, s, hand)
            online.observe("g", win)
            if s in pending:
                pa, pf = pending.pop(s)
                err_a.append(nmse(adapted, pa, hand))
                err_f.append(nmse(frozen, pf, hand))
            if not win.full:
                continue
            arr = win.array()[None]
            pending[s + k] = (predict_deg(adapted, arr, k)[0], predict_deg(frozen, arr, k)[0])
            online.predicted(["g"], [win], k)
            if online.ring.size >= 128 and online._new >= online.every:
                online.update_round(n_steps=16)
    secs = time.perf_counter() - t0
    n = len(err_a)
    print(f"model {args.model} on {len(ts.takes)} takes of {ts.users}, horizon {20 * k} ms")
    print(f"{n} predictions, {online.rounds} update rounds ({online.accepted} published,"
          f" {online.rejected} refused by the guard), {secs:.1f} s")  # fmt: skip
    print(f"{'block':>6}{'predictions':>13}{'frozen MSE':>12}{'adapted MSE':>13}{'change':>8}")
    edges = np.linspace(0, n, args.blocks + 1).astype(int)
    for b in range(args.blocks):
        fa = np.mean(err_f[edges[b] : edges[b + 1]])
        aa = np.mean(err_a[edges[b] : edges[b + 1]])
        change = 100 * (aa / fa - 1)
        print(f"{b + 1:>6}{edges[b + 1] - edges[b]:>13}{fa:>12.6f}{aa:>13.6f}{change:>7.1f}%")
    fa, aa = np.mean(err_f), np.mean(err_a)
    print(f"{'all':>6}{n:>13}{fa:>12.6f}{aa:>13.6f}{100 * (aa / fa - 1):>7.1f}%")


if __name__ == "__main__":
    main()
