"""What serving costs with the selector: every candidate, scored and chosen, per glove sample.

The service's path for one batch of N gloves (one sample each): the hindsight scoring of the
sample (`Selector.observe`, per glove), every candidate at once (`candidates_deg`: hold, CV,
Kalman, ridge, the learned model), the normalization, and the choice (`Selector.serve`, per
glove). Goal: ≤ 50 µs per glove per sample, batched.

Two rows per batch size: `one` is a single horizon (`--horizon-ms`, what the service served
before trajectories), `trajectory` is what it serves now: every candidate at every horizon of
the model (`candidate_steps_deg`, one actor call) and the selector's choice per step; with
`--messages` a third row times building the N `Prediction` messages alone
(`Predictor._prediction`, the whole trajectory each). `--selector earlier` times the selector
from before issue 17 (pooled over the joints, no combination, half-life 25) on the same paths.
`--selector frozen` times the copy of the selector as it was before it was vectorized
(`tests/predictor/selector_reference.py`). `--split` also prints the trajectory row's three
parts, timed in the same loop: the hindsight scoring (`observe_batch`, with the truths'
normalization), the candidates (`candidate_steps_deg` and normalization) and the choice
(`serve_steps`, back to degrees).

`--equivalence PATH...` times nothing: it replays the takes under PATH (each person one glove,
all of them in each batch, each take a gap) through the served selector and the frozen copy
side by side, every step of the trajectory, and prints how many served names differ and the
largest difference of a served hand.

    python benchmarks/predictor_candidates.py --repeat 300 --batches 1,10,100 --messages --split
    python benchmarks/predictor_candidates.py --model services/predictor/models/people_001-015.pt \
        --equivalence ../shared/data/asl_dataglove/016 ../shared/data/asl_dataglove/017
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from services.predictor.data import WINDOW, load_takes
from services.predictor.engine import candidate_steps_deg, candidates_deg, to_message_range
from services.predictor.model import PredictorModel
from services.predictor.selector import Selector, bank_for_model
from services.predictor.service import Predictor, _Pending
from shared.schemas import GloveSample, HandAngles

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", type=Path, default=ROOT / "services/predictor/models/default.pt")
    ap.add_argument("--repeat", type=int, default=300)
    ap.add_argument("--batches", default="1,10,100")
    ap.add_argument("--horizon-ms", type=int, default=20)
    ap.add_argument(
        "--selector",
        choices=("default", "earlier", "frozen"),
        default="default",
        help="earlier: pooled over the joints, no combination, half-life 25 (before issue 17); "
        "frozen: the selector before it was vectorized",
    )
    ap.add_argument("--messages", action="store_true", help="also build the Prediction messages")
    ap.add_argument("--split", action="store_true", help="the trajectory row's parts apart")
    ap.add_argument("--equivalence", type=Path, nargs="+", help="replay these takes instead")
    args = ap.parse_args()
    options: dict[str, Any] = (
        {"per_joint": False, "combine": False, "halflife": 25.0}
        if args.selector == "earlier"
        else {}
    )
    torch.set_num_threads(1)
    model = PredictorModel.load(args.model)
    if args.equivalence:
        equivalence(model, args.equivalence)
        return
    make: Any = Selector
    if args.selector == "frozen":
        from tests.predictor.selector_reference import Selector as Frozen

        make = Frozen
    bank = bank_for_model(model)
    norm = model.normalizer
    k = args.horizon_ms // 20
    rng = np.random.default_rng(0)
    print(
        f"model {args.model.name}, candidates {', '.join(bank.names)}, horizon {20 * k} ms, "
        f"selector {args.selector}"
    )
    print(f"{'path':>11}{'gloves':>7}{'p50 µs/batch':>14}{'p99 µs/batch':>14}"
          f"{'p50 µs/glove':>14}{'p99 µs/glove':>14}")  # fmt: skip
    ks = tuple(sorted(model.horizons))
    split: list[str] = []
    for n in (int(b) for b in args.batches.split(",")):
        walk = np.cumsum(rng.normal(0, 1.0, (args.repeat + 40, n, 7)), axis=0) + 20.0
        paths = ("one", "trajectory", "messages") if args.messages else ("one", "trajectory")
        for path in paths:
            sel = make(bank.names, **options)
            gloves = [f"g{i}" for i in range(n)]
            times = []
            parts: list[tuple[float, float, float]] = []  # trajectory: scoring, candidates, choice
            for step in range(20, args.repeat + 20):
                wins = np.transpose(walk[step - 19 : step + 1], (1, 0, 2))  # (n, 20, 7)
                if path == "messages":  # the inputs of the message step, made untimed
                    items = [_Pending(_sample(f"g{g}", step, wins[g, -1]), 0) for g in range(n)]
                    many = norm.transform(candidate_steps_deg(bank, norm, wins, ks))
                    _, served = sel.serve_steps(gloves, [step] * n, ks, many)
                    out = to_message_range(norm.inverse(served).reshape(-1, 7))
                    out = out.reshape(served.shape)
                t0 = time.perf_counter()
                if path == "messages":
                    for g, item in enumerate(items):
                        Predictor._prediction(None, item, ks, k, out[:, g], "x")  # type: ignore[arg-type]
                    times.append((time.perf_counter() - t0) * 1e6)
                    continue
                truth = norm.transform(wins[:, -1])
                sel.observe_batch(gloves, [step] * n, truth)
                if path == "one":
                    cands = norm.transform(candidates_deg(bank, norm, wins, k))
                    _, hands = sel.serve_batch(gloves, [step] * n, k, cands)
                    norm.inverse(hands)
                else:
                    t1 = time.perf_counter()
                    many = norm.transform(candidate_steps_deg(bank, norm, wins, ks))
                    t2 = time.perf_counter()
                    _, served = sel.serve_steps(gloves, [step] * n, ks, many)
                    to_message_range(norm.inverse(served).reshape(-1, 7))
                    t3 = time.perf_counter()
                    parts.append(((t1 - t0) * 1e6, (t2 - t1) * 1e6, (t3 - t2) * 1e6))
                times.append((time.perf_counter() - t0) * 1e6)
            t = np.asarray(times[20:])
            p50, p99 = np.percentile(t, 50), np.percentile(t, 99)
            print(f"{path:>11}{n:>7}{p50:>14.1f}{p99:>14.1f}{p50 / n:>14.2f}{p99 / n:>14.2f}")
            if parts:
                per = np.asarray(parts[20:]) / n
                q50, q99 = np.percentile(per, 50, axis=0), np.percentile(per, 99, axis=0)
                cells = (f"{a:>10.2f}{b:>8.2f}" for a, b in zip(q50, q99, strict=True))
                split.append(f"{n:>7}" + "".join(cells))
    if args.split:
        print("trajectory split, µs per glove (p50, p99 of each part on its own)")
        heads = "".join(f"{h:>10}{'p99':>8}" for h in ("scoring", "candid.", "choice"))
        print(f"{'gloves':>7}{heads}")
        print("\n".join(split))


def equivalence(model: PredictorModel, paths: list[Path]) -> None:
    """The served selector and the frozen copy fed the same batches (see the module)."""
    from tests.predictor.selector_reference import Selector as Frozen

    bank, norm = bank_for_model(model), model.normalizer
    ks = tuple(sorted(model.horizons))
    ts = load_takes(paths, "all")
    people = sorted({t.user for t in ts.takes})
    takes = {
        u: [a for t, a in zip(ts.takes, ts.angles, strict=True) if t.user == u] for u in people
    }
    cands: dict[str, list[np.ndarray]] = {u: [] for u in people}  # per take (K, C, N, 7)
    for u in people:
        for a in takes[u]:
            idx = np.arange(WINDOW - 1, len(a))
            win = a[idx[:, None] + np.arange(-WINDOW + 1, 1)[None, :]]
            cands[u].append(norm.transform(candidate_steps_deg(bank, norm, win, ks)))
    plan = {u: [(i, p) for i, a in enumerate(takes[u]) for p in range(len(a))] for u in people}
    new, old = Selector(bank.names), Frozen(bank.names)
    served = differ = combined = 0
    worst = 0.0
    for t in range(max(len(v) for v in plan.values())):
        seen: list[tuple[str, int, np.ndarray]] = []
        batch: list[tuple[str, int, np.ndarray]] = []
        for u in (u for u in people if t < len(plan[u])):
            i, p = plan[u][t]
            seq = 100_000 * i + p
            if p == 0:  # a new take: a gap
                new.reset_pending(u)
                old.reset_pending(u)
            else:
                seen.append((u, seq, norm.transform(takes[u][i][p][None])[0]))
            if p >= WINDOW - 1:
                batch.append((u, seq, cands[u][i][:, :, p - WINDOW + 1]))
        if seen:
            truth = np.stack([a for _, _, a in seen])
            for sel in (new, old):
                sel.observe_batch([g for g, _, _ in seen], [q for _, q, _ in seen], truth)
        if not batch:
            continue
        gloves, seqs = [g for g, _, _ in batch], [q for _, q, _ in batch]
        c = np.stack([c for _, _, c in batch], axis=2)  # (K, C, N, 7)
        names_a, hands_a = new.serve_steps(gloves, seqs, ks, c)
        names_b, hands_b = old.serve_steps(gloves, seqs, ks, c)
        served += len(gloves) * len(ks)
        for row_a, row_b in zip(names_a, names_b, strict=True):
            differ += sum(a != b for a, b in zip(row_a, row_b, strict=True))
            combined += row_a.count("combined")
        worst = max(worst, float(np.abs(hands_a - hands_b).max()))
    print(
        f"{', '.join(str(p) for p in paths)}: {len(people)} gloves, {served} (glove, step) "
        f"served, {combined} of them 'combined'; names differing: {differ}; largest "
        f"|served hand − frozen's|: {worst:.2g} (normalized units)"
    )


def _sample(glove: str, seq: int, hand: np.ndarray) -> GloveSample:
    angles = to_message_range(hand[None, :])[0]
    return GloveSample(
        glove=glove, seq=seq, t_sense_ns=10**18 + seq * 20_000_000,
        hand=HandAngles.from_array(angles), source="synthetic",
    )  # fmt: skip


if __name__ == "__main__":
    main()
