"""Inference time per glove sample: the actor called directly (batched) vs SB3's predict().

    .venv/bin/python benchmarks/predictor_inference.py [--model FILE] [--repeat 2000]

Prints p50 and p99 per call and per glove sample for batches of 1, 10 and 100 windows, with
the whole service path (`predict_deg`: recentring, normalization, ridge base, actor, mapping
back) and with the bare actor; and SB3's `predict()` on one observation for comparison.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from services.predictor.engine import predict_deg
from services.predictor.model import PredictorModel
from services.predictor.settings import DEFAULT_MODEL
from shared.recordings import load_recordings

DATA = Path(__file__).resolve().parents[1] / "tests" / "fixtures" / "asl_small"


def pct(xs: list[float]) -> tuple[float, float]:
    a = np.asarray(xs) * 1e6
    return float(np.percentile(a, 50)), float(np.percentile(a, 99))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", type=Path, default=DEFAULT_MODEL)
    ap.add_argument("--repeat", type=int, default=2000)
    args = ap.parse_args()
    torch.set_num_threads(1)
    model = PredictorModel.load(args.model)
    takes = load_recordings([DATA], "dynamic")
    wins = np.stack([t.angles[i : i + 20] for t in takes for i in range(0, len(t) - 20, 5)])
    rng = np.random.default_rng(0)
    print(f"model {args.model.name} ({model.kind}), horizon 20 ms, {args.repeat} calls each")
    print(f"{'path':<34}{'batch':>6}{'p50 µs/call':>13}{'p99 µs/call':>13}{'p99 µs/glove':>14}")
    for batch in (1, 10, 100):
        for name in ("predict_deg (service path)", "actor only"):
            times = []
            for _ in range(args.repeat):
                x = wins[rng.integers(0, len(wins), size=batch)]
                if name.startswith("actor"):
                    obs = torch.as_tensor(
                        model.obs(model.normalizer.transform(x), 1), dtype=torch.float32
                    )
                    t0 = time.perf_counter()
                    with torch.no_grad():
                        model.actor_for(1)(obs)
                else:
                    t0 = time.perf_counter()
                    predict_deg(model, x, 1)
                times.append(time.perf_counter() - t0)
            p50, p99 = pct(times)
            print(f"{name:<34}{batch:>6}{p50:>13.1f}{p99:>13.1f}{p99 / batch:>14.2f}")
    from stable_baselines3 import DDPG  # noqa: F401  (only to time predict() honestly)

    from services.predictor.data import fit_normalizer, load_takes, make_windows, phys_bounds_norm
    from services.predictor.env import HandMotionEnv
    from services.predictor.policy import DDPGConfig, make_agent

    ts = load_takes([DATA])
    norm = fit_normalizer(ts)
    train = {1: make_windows(ts, norm, 1)}
    env = HandMotionEnv(train, model, [1]) if model.kind == "ddpg_paper" else None
    if env is None:
        from services.predictor.policy import train_ddpg

        tiny = train_ddpg(
            "ddpg_paper",
            train,
            {},
            norm,
            phys_bounds_norm(norm),
            DDPGConfig(steps=60, learning_starts=50),
        )
        env = HandMotionEnv(train, tiny, [1])
    agent = make_agent(env, DDPGConfig(), 0.99)
    obs0, _ = env.reset(seed=0)
    times = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        agent.predict(obs0, deterministic=True)
        times.append(time.perf_counter() - t0)
    p50, p99 = pct(times)
    print(f"{'SB3 predict() (one obs)':<34}{1:>6}{p50:>13.1f}{p99:>13.1f}{p99:>14.2f}")


if __name__ == "__main__":
    main()
