"""The DDPG environment (both checkers), a tiny training, save/load/predict, the CLI."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from services.predictor.data import (
    fit_normalizer,
    load_takes,
    make_windows,
    phys_bounds_norm,
)
from services.predictor.env import HandMotionEnv
from services.predictor.model import PredictorModel
from services.predictor.policy import DDPGConfig, check_env_all, train_ddpg
from shared.handmath import MinMaxNormalizer
from tests.predictor.conftest import FIXTURE

ROOT = Path(__file__).resolve().parents[2]


def _data() -> tuple[dict, MinMaxNormalizer, tuple]:  # type: ignore[type-arg]
    ts = load_takes([FIXTURE / "001", FIXTURE / "002"])
    norm = fit_normalizer(ts)
    return {k: make_windows(ts, norm, k) for k in (1, 3)}, norm, phys_bounds_norm(norm)


@pytest.mark.parametrize("kind", ["ddpg_paper", "ddpg"])
def test_environment_passes_gymnasium_and_sb3_checkers(kind: str) -> None:
    train, norm, bounds = _data()
    model = train_ddpg(kind, train, {}, norm, bounds, DDPGConfig(steps=120, learning_starts=50))  # type: ignore[arg-type]
    env = HandMotionEnv(train, model, [1, 3] if kind == "ddpg" else [1])
    check_env_all(env)
    obs, _info = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    _, reward, terminated, _truncated, _ = env.step(np.zeros(7, np.float32))
    assert reward <= 0.0 and not terminated


def test_paper_reward_is_minus_weighted_squared_error() -> None:
    train, norm, bounds = _data()
    model = train_ddpg(
        "ddpg_paper", train, {}, norm, bounds, DDPGConfig(steps=60, learning_starts=50)
    )
    env = HandMotionEnv(train, model, [1])
    env.reset(seed=0)
    _x, y = env._ep
    a = np.full(7, 0.2, np.float32)
    pred = bounds[0] + (bounds[1] - bounds[0]) / 2 * (1 + 0.2)
    _, reward, _, _, _ = env.step(a)
    assert reward == pytest.approx(-np.sum((pred - y[0]) ** 2) / 7, rel=1e-5)


def test_tiny_training_save_load_predict(tiny_model_path: Path, tmp_path: Path) -> None:
    model = PredictorModel.load(tiny_model_path)
    assert model.kind == "ddpg" and model.window == 20 and model.horizons == (1, 2, 3, 4, 5)
    assert model.provenance["steps"] == 300 and model.provenance["takes"] > 0
    ts = load_takes([FIXTURE / "003"])
    w = make_windows(ts, model.normalizer, 2)
    p1 = model.predict(w.x, 2)
    assert p1.shape == (len(w), 7) and np.all(np.isfinite(p1))
    lo, hi = model.bounds
    assert np.all(p1 >= lo - 1e-9) and np.all(p1 <= hi + 1e-9)
    model.save(tmp_path / "again.pt")
    again = PredictorModel.load(tmp_path / "again.pt")
    assert np.allclose(again.predict(w.x, 2), p1)
    # the kept actor is never worse than its start (the ridge) on validation people
    hist = model.provenance["validation_mse"]
    kept = [v for t, v in hist if t == model.provenance["kept_step"]]
    assert kept and kept[0] <= hist[0][1]


def test_direct_actor_call_matches_sb3_predict() -> None:
    from stable_baselines3 import DDPG

    from services.predictor.policy import extract_networks, make_agent

    train, norm, bounds = _data()
    model = train_ddpg(
        "ddpg_paper", train, {}, norm, bounds, DDPGConfig(steps=60, learning_starts=50)
    )
    env = HandMotionEnv(train, model, [1])
    agent: DDPG = make_agent(env, DDPGConfig(steps=200, learning_starts=50), 0.99)
    agent.learn(200)
    actor, _ = extract_networks(agent)
    obs = np.stack([env.reset(seed=i)[0] for i in range(5)])
    sb3, _ = agent.predict(obs, deterministic=True)
    with torch.no_grad():
        mine = actor(torch.as_tensor(obs)).numpy()
    assert np.allclose(sb3, mine, atol=1e-6)


def test_evaluate_cli_writes_the_interface_json(tmp_path: Path) -> None:
    out = tmp_path / "eval.json"
    cmd = [
        sys.executable, "-m", "services.stack.cli", "predictor", "evaluate",
        "--train", str(FIXTURE / "001"), "--train", str(FIXTURE / "002"),
        "--test", str(FIXTURE / "003"), "--signs", "dynamic", "--horizons", "20,60",
        "--predictors", "hold,constant_velocity,kalman,linear", "--json", str(out),
    ]  # fmt: skip
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120, env=env)
    assert res.returncode == 0, res.stderr
    assert "Table 2 — horizon 20 ms" in res.stdout and "Overall MSE" in res.stdout
    assert "0.014206" in res.stdout  # the paper's column beside ours at 20 ms
    report = json.loads(out.read_text())
    joints = ["thumb", "index", "middle", "ring", "little", "palm_x", "palm_y"]
    assert list(report["normalization"]["min"]) == joints
    assert list(report["normalization"]["max"]) == joints
    got = {(r["predictor"], r["horizon_ms"]) for r in report["results"]}
    assert got == {
        (p, h) for p in ("hold", "constant_velocity", "kalman", "linear") for h in (20, 60)
    }
    for r in report["results"]:
        assert set(r["mse"]) == {"overall", *joints} and set(r["rmse_deg"]) == {"overall", *joints}
        assert r["n"] > 0
        assert r["mse"]["overall"] == pytest.approx(np.mean([r["mse"][j] for j in joints]))
    hold = {
        r["horizon_ms"]: r["mse"]["overall"] for r in report["results"] if r["predictor"] == "hold"
    }
    assert hold[60] > hold[20]  # further ahead is harder


def test_evaluate_cli_rejects_an_unknown_predictor(tmp_path: Path) -> None:
    cmd = [
        sys.executable, "-m", "services.stack.cli", "predictor", "evaluate",
        "--train", str(FIXTURE / "001"), "--test", str(FIXTURE / "003"),
        "--predictors", "hold,oracle",
    ]  # fmt: skip
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "unknown predictor 'oracle'" in res.stderr


def test_train_cli_writes_a_model_file_with_its_provenance(tmp_path: Path) -> None:
    out = tmp_path / "m.pt"
    cmd = [
        sys.executable, "-m", "services.stack.cli", "predictor", "train",
        "--data", str(FIXTURE), "--out", str(out), "--steps", "200", "--horizons", "20,60",
    ]  # fmt: skip
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    model = PredictorModel.load(out)
    assert model.horizons == (1, 3) and model.kind == "ddpg"
    assert model.provenance["users"] == ["001", "002", "003"]
    assert model.provenance["validation_users"] == ["003"]
    assert set(model.normalizer.to_dict()["min"]) == {
        "thumb", "index", "middle", "ring", "little", "palm_x", "palm_y",
    }  # fmt: skip
    assert out.stat().st_size < 2_000_000


def test_service_refuses_to_start_without_a_model(tmp_path: Path) -> None:
    cmd = [sys.executable, "-m", "services.predictor", "--model", str(tmp_path / "none.pt")]
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "no model file" in res.stderr


def test_the_shipped_default_model_loads_and_says_what_it_saw() -> None:
    from services.predictor.settings import DEFAULT_MODEL

    model = PredictorModel.load(DEFAULT_MODEL)
    assert model.kind == "ddpg" and model.window == 20 and model.horizons == (1, 2, 3, 4, 5)
    assert DEFAULT_MODEL.stat().st_size < 3_000_000
    prov = model.provenance
    assert prov["users"] == [f"{i:03d}" for i in range(1, 21)] and prov["steps"] == 50_000
    assert len(model.joint_weights) == 7
    ts = load_takes([FIXTURE], "dynamic")
    w = make_windows(ts, model.normalizer, 1)
    assert np.all(np.isfinite(model.predict(w.x, 1)))


def test_leave_people_out_cross_validation_pools_every_fold() -> None:
    from services.predictor.evaluate import evaluate

    report = evaluate([FIXTURE], [], signs="dynamic", horizons_ms=[20], predictors=["hold"], cv=3)
    folds = report["data"]["test"]["folds"]
    assert sorted(u for f in folds for u in f["test_users"]) == ["001", "002", "003"]
    ts = load_takes([FIXTURE], "dynamic")
    expected = sum(len(a) - 20 for a in ts.angles)  # every window of every person, once
    assert report["results"][0]["n"] == expected


def _weights(model: PredictorModel) -> list[torch.Tensor]:
    return [p.detach().clone() for k in sorted(model.actors) for p in model.actors[k].parameters()]


@pytest.mark.parametrize("kind", ["ddpg_paper", "ddpg"])
def test_training_twice_with_one_seed_gives_the_same_model(kind: str) -> None:
    """Stable-Baselines3's determinism test: same seed, same data → the same weights; another
    seed → other weights."""
    train, norm, bounds = _data()
    val = {k: w for k, w in train.items()} if kind == "ddpg" else {}

    def fit(seed: int) -> list[torch.Tensor]:
        cfg = DDPGConfig(steps=120, learning_starts=50, seed=seed)
        return _weights(train_ddpg(kind, train, val, norm, bounds, cfg))  # type: ignore[arg-type]

    first, again, other = fit(3), fit(3), fit(4)
    assert len(first) == len(again) > 0
    assert all(torch.equal(a, b) for a, b in zip(first, again, strict=True))
    assert not all(torch.equal(a, b) for a, b in zip(first, other, strict=True))
