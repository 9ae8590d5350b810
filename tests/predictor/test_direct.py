"""The `direct` kind: a tiny one trained on the fixture takes, its file, its predictions."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from services.predictor.data import load_takes, make_windows
from services.predictor.direct import DirectConfig, multi_windows
from services.predictor.model import PredictorModel
from services.predictor.selector import bank_for_model
from services.predictor.train import train_model
from shared.schemas import Prediction
from tests.predictor.conftest import FIXTURE
from tests.predictor.streamed import service_vs_replay

ROOT = Path(__file__).resolve().parents[2]
TINY = DirectConfig(hidden=(16, 8), epochs=2, patience=1)


@pytest.fixture(scope="module")
def tiny_direct(tmp_path_factory: pytest.TempPathFactory) -> Path:
    model = train_model([FIXTURE], kind="direct", signs="all", direct=TINY, val_signs="dynamic")
    path = tmp_path_factory.mktemp("direct") / "direct.pt"
    model.save(path)
    return path


def _windows(model: PredictorModel, k: int) -> np.ndarray:
    ts = load_takes([FIXTURE / "003"], "dynamic")
    return make_windows(ts, model.normalizer, k).x


def test_tiny_direct_saves_loads_and_says_what_it_saw(tiny_direct: Path) -> None:
    model = PredictorModel.load(tiny_direct)
    assert model.kind == "direct" and model.window == 20 and model.horizons == (1, 2, 3, 4, 5)
    prov = model.provenance
    assert prov["fit_users"] == ["001", "002"] and prov["validation_users"] == ["003"]
    assert prov["validation_signs"] == "dynamic" and prov["training_windows"] > 100
    assert len(prov["validation_x_hold"]) == 5 and "trained_at" in prov
    assert tiny_direct.stat().st_size < 2_000_000
    x = _windows(model, 2)
    again = PredictorModel.load(tiny_direct)
    assert np.array_equal(again.predict(x, 2), model.predict(x, 2))


def test_predict_shapes_bounds_and_steps_equal_predict_per_step(tiny_direct: Path) -> None:
    model = PredictorModel.load(tiny_direct)
    x = _windows(model, 1)
    ks = [1, 3, 5]
    steps = model.predict_steps(x, ks)
    assert steps.shape == (3, len(x), 7) and np.all(np.isfinite(steps))
    lo, hi = model.bounds
    assert np.all(steps >= lo - 1e-9) and np.all(steps <= hi + 1e-9)
    for i, k in enumerate(ks):
        one = model.predict(x, k)
        assert one.shape == (len(x), 7)
        assert np.allclose(one, steps[i], atol=1e-12)
    # a batch of one window gives what it gives in a batch
    assert np.allclose(model.predict(x[:1], 4), model.predict(x, 4)[:1], atol=1e-6)


def test_the_service_still_offers_the_ridge_beside_it(tiny_direct: Path) -> None:
    model = PredictorModel.load(tiny_direct)
    bank = bank_for_model(model)
    assert bank.names == ("hold", "constant_velocity", "kalman", "ridge", "learned")
    x = _windows(model, 2)
    ridge = bank.fns[3](x, 2)
    assert ridge.shape == (len(x), 7) and not np.allclose(ridge, model.predict(x, 2))


def test_an_ensemble_averages_its_networks() -> None:
    cfg = DirectConfig(
        hidden=(8,), epochs=1, patience=1, nets=2, base="hold", member_signs=("all", "dynamic")
    )
    model = train_model([FIXTURE], kind="direct", direct=cfg)
    assert sorted(model.actors) == [0, 1] and model.options["base"] == "hold"
    model.bounds = (np.full(7, -np.inf), np.full(7, np.inf))  # no clipping: plain averages
    x = _windows(model, 1)
    both = model.predict(x, 1)
    nets = dict(model.actors)
    alone = []
    for i in (0, 1):
        model.actors = {0: nets[i]}
        alone.append(model.predict(x, 1))
    assert np.allclose(both, (alone[0] + alone[1]) / 2, atol=1e-6)
    assert not np.allclose(alone[0], alone[1])


def test_multi_windows_are_make_windows_at_every_horizon() -> None:
    from services.predictor.data import fit_normalizer

    ts = load_takes([FIXTURE / "001"], "dynamic")
    norm = fit_normalizer(ts)
    mw = multi_windows(ts, norm, (1, 3))
    for i, k in enumerate((1, 3)):
        one = make_windows(ts, norm, k)
        got = mw.at(i)
        assert np.array_equal(got.x, one.x) and np.array_equal(got.y, one.y)


def test_train_cli_writes_a_direct_model(tmp_path: Path) -> None:
    out = tmp_path / "d.pt"
    cmd = [
        sys.executable, "-m", "services.stack.cli", "predictor", "train", "--kind", "direct",
        "--data", str(FIXTURE), "--out", str(out), "--epochs", "1", "--hidden", "8",
        "--horizons", "20,60", "--val-signs", "dynamic", "--nets", "2",
        "--member-signs", "all,dynamic",
    ]  # fmt: skip
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "direct 1/2 epoch 1" in res.stderr and "direct 2/2 epoch 1" in res.stderr
    model = PredictorModel.load(out)
    assert model.kind == "direct" and model.horizons == (1, 3) and len(model.actors) == 2
    assert model.provenance["users"] == ["001", "002", "003"]
    assert model.provenance["command"].startswith("greentwin predictor train --kind direct")


async def test_the_service_serves_a_direct_model_as_the_replay_scores(tiny_direct: Path) -> None:
    """The service's handler and batch with a direct model publish what `served` scores."""
    takes = load_takes([FIXTURE / "002"], "dynamic").angles[:2]

    def whole(pred: Prediction) -> None:
        assert len(pred.points) == 5  # the whole trajectory, 20–100 ms

    live, expect, _ = await service_vs_replay(tiny_direct, takes, on_prediction=whole)
    assert np.allclose(live, expect, atol=1e-4)
