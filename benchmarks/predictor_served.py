"""The "never worse than the simple thing" goals, on every data set at hand.

For each data set, `greentwin predictor evaluate --model FILE --predictors
hold,constant_velocity,model,served` (the same code path), then per horizon:
served / min(hold, constant velocity) (goal ≤ 1.05 everywhere) and served / hold (goal on the
glove's held-out people: ≤ 0.5 at 20 ms, ≤ 0.35 at 100 ms).

    python benchmarks/predictor_served.py --model /tmp/pred/ablation/pretrain_only.pt \
        --glove ../shared/data/asl_dataglove --people 016,017,018,019,020 --out /tmp/pred/served

Data sets: the glove's held-out people (dynamic signs, static signs), and synthetic smooth
motion (written by `services/predictor/synthetic.py` under --out: smooth, and with 1° noise).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import torch

from services.predictor.evaluate import evaluate, people_seen
from services.predictor.model import PredictorModel
from services.predictor.synthetic import generate

PREDICTORS = ("hold", "constant_velocity", "model", "served")


def ratios(report: dict[str, Any]) -> list[dict[str, Any]]:
    by: dict[int, dict[str, float]] = {}
    for r in report["results"]:
        by.setdefault(int(r["horizon_ms"]), {})[r["predictor"]] = float(r["mse"]["overall"])
    rows = []
    for h, m in sorted(by.items()):
        simple = min(m["hold"], m["constant_velocity"])
        rows.append(
            {
                "horizon_ms": h,
                **m,
                "served_vs_simple": m["served"] / simple,
                "served_vs_hold": m["served"] / m["hold"],
                "model_vs_hold": m["model"] / m["hold"],
            }
        )
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", type=Path, required=True)
    ap.add_argument("--glove", type=Path, default=Path("../shared/data/asl_dataglove"))
    ap.add_argument("--people", default="016,017,018,019,020")
    ap.add_argument("--out", type=Path, default=Path("/tmp/pred/served"))
    ap.add_argument("--synthetic-seed", type=int, default=0)
    args = ap.parse_args()
    torch.set_num_threads(1)
    model = PredictorModel.load(args.model)
    test_people = args.people.split(",")
    seen = sorted(set(people_seen(model)) & set(test_people))
    if seen:
        print(f"warning: the model saw {seen}: these numbers are in-sample")
    glove = [args.glove / p for p in test_people]
    synth = args.out / f"synthetic_smooth_{args.synthetic_seed}"
    noisy = args.out / f"synthetic_noisy_{args.synthetic_seed}"
    generate(synth, seed=args.synthetic_seed)
    generate(noisy, seed=args.synthetic_seed, noise_deg=1.0)
    sets: list[tuple[str, list[Path], str]] = [
        ("glove held-out, dynamic", glove, "dynamic"),
        ("glove held-out, static", glove, "static"),
        ("synthetic smooth (σ 0.05°)", [synth], "dynamic"),
        ("synthetic noisy (σ 1°)", [noisy], "dynamic"),
    ]
    results: list[dict[str, Any]] = []
    summary = {"model": str(args.model), "people_seen": people_seen(model), "sets": results}
    print(f"model {args.model}: saw {people_seen(model)}; glove test people {test_people}")
    print(f"{'data set':<28}{'ms':>5}{'hold':>11}{'CV':>11}{'model':>11}{'served':>11}"
          f"{'÷simple':>9}{'÷hold':>8}")  # fmt: skip
    for name, paths, signs in sets:
        rep = evaluate([], paths, signs=signs, predictors=PREDICTORS, model_path=args.model)  # type: ignore[arg-type]
        rows = ratios(rep)
        results.append({"name": name, "rows": rows, "served_counts": rep.get("served_counts")})
        for r in rows:
            print(
                f"{name:<28}{r['horizon_ms']:>5}{r['hold']:>11.6f}{r['constant_velocity']:>11.6f}"
                f"{r['model']:>11.6f}{r['served']:>11.6f}{r['served_vs_simple']:>9.3f}"
                f"{r['served_vs_hold']:>8.3f}"
            )
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "served.json").write_text(json.dumps(summary, indent=1))
    worst = max(r["served_vs_simple"] for s in results for r in s["rows"])
    print(f"worst served ÷ min(hold, CV): {worst:.3f} (goal ≤ 1.05)")


if __name__ == "__main__":
    main()
