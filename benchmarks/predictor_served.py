"""The "never worse than the simple thing" goals, on every data set at hand.

For each data set, `greentwin predictor evaluate --model FILE --predictors
hold,constant_velocity,model,served` (the same code path), then per horizon:
served / min(hold, constant velocity) (goal ≤ 1.05 everywhere) and served / hold (goal on the
glove's held-out people: ≤ 0.5 at 20 ms, ≤ 0.35 at 100 ms).

    python benchmarks/predictor_served.py --model /tmp/pred/ablation/pretrain_only.pt \
        --glove ../shared/data/asl_dataglove --people 016,017,018,019,020 --out /tmp/pred/served

Data sets: the glove's held-out people (dynamic signs, static signs), the same takes
**transformed** into other finger ranges (each finger angle a ↦ 0.5·a + 5 and a ↦ 0.6·a + 15,
written under --out: a transformed recording standing in for a glove with other ranges, not a
new glove), and synthetic smooth motion (written by `services/predictor/synthetic.py` under
--out: smooth, and with 1° noise; each invented person has its own ranges).

`served_norm` is `served` with per-glove normalization of the learned candidates' input
(`services/predictor/glove_norm.py`), scored beside it on every set (÷simple and ÷hold of
both are printed).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

from services.predictor.evaluate import evaluate, people_seen
from services.predictor.model import PredictorModel
from services.predictor.synthetic import generate

PREDICTORS = ("hold", "constant_velocity", "model", "served", "served_norm")
TRANSFORMS = {"×0.5+5": (0.5, 5.0), "×0.6+15": (0.6, 15.0)}


def transformed(src: list[Path], out: Path, scale: float, offset: float) -> Path:
    """The takes of `src` with every finger angle a ↦ scale·a + offset (palm untouched), in
    the data set's layout under `out` (its segments_index.csv rows copied)."""
    import csv

    from shared.recordings import load_recordings, write_take

    for take in load_recordings(src):
        a = take.angles.copy()
        a[:, :5] = np.clip(scale * a[:, :5] + offset, 0.0, 45.0)
        write_take(out / take.user / take.path.name, take.t_ms, a)
    index = src[0].parent / "segments_index.csv"
    if index.exists():
        users = {p.name for p in src}
        with index.open(newline="") as f:
            rows = [r for r in csv.DictReader(f) if r["user"] in users]
        with (out / "segments_index.csv").open("w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    (out / "README.md").write_text(
        f"Transformed recordings: the takes of {', '.join(p.name for p in src)} with each finger "
        f"angle a -> {scale}*a + {offset} (palm untouched), written by "
        "benchmarks/predictor_served.py. Not a new glove: a recorded one moved into other "
        "finger ranges.\n"
    )
    return out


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
                "norm_vs_simple": m["served_norm"] / simple,
                "norm_vs_hold": m["served_norm"] / m["hold"],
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
    moved = {
        name: transformed(glove, args.out / f"transformed_{i}", *t)
        for i, (name, t) in enumerate(TRANSFORMS.items())
    }
    sets: list[tuple[str, list[Path], str]] = [
        ("glove held-out, dynamic", glove, "dynamic"),
        ("glove held-out, static", glove, "static"),
        *((f"transformed fingers {n}, dyn.", [p], "dynamic") for n, p in moved.items()),
        ("synthetic smooth (σ 0.05°)", [synth], "dynamic"),
        ("synthetic noisy (σ 1°)", [noisy], "dynamic"),
    ]
    results: list[dict[str, Any]] = []
    summary = {"model": str(args.model), "people_seen": people_seen(model), "sets": results}
    print(f"model {args.model}: saw {people_seen(model)}; glove test people {test_people}")
    print(f"{'data set':<32}{'ms':>5}{'hold':>11}{'CV':>11}{'model':>11}{'served':>11}"
          f"{'÷simple':>9}{'÷hold':>8}{'+norm':>11}{'÷simple':>9}{'÷hold':>8}")  # fmt: skip
    for name, paths, signs in sets:
        rep = evaluate([], paths, signs=signs, predictors=PREDICTORS, model_path=args.model)  # type: ignore[arg-type]
        rows = ratios(rep)
        results.append(
            {
                "name": name,
                "rows": rows,
                "served_counts": rep.get("served_counts"),
                "served_norm_counts": rep.get("served_norm_counts"),
            }
        )
        for r in rows:
            print(
                f"{name:<32}{r['horizon_ms']:>5}{r['hold']:>11.6f}{r['constant_velocity']:>11.6f}"
                f"{r['model']:>11.6f}{r['served']:>11.6f}{r['served_vs_simple']:>9.3f}"
                f"{r['served_vs_hold']:>8.3f}{r['served_norm']:>11.6f}"
                f"{r['norm_vs_simple']:>9.3f}{r['norm_vs_hold']:>8.3f}"
            )
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "served.json").write_text(json.dumps(summary, indent=1))
    worst = max(r["served_vs_simple"] for s in results for r in s["rows"])
    worst_n = max(r["norm_vs_simple"] for s in results for r in s["rows"])
    print(f"worst served ÷ min(hold, CV): {worst:.3f}, with per-glove normalization "
          f"{worst_n:.3f} (goal ≤ 1.05)")  # fmt: skip


if __name__ == "__main__":
    main()
