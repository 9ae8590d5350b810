"""`evaluate --model` and `served` on the fixtures; the service publishes what `served` scores."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from services.predictor.data import load_takes
from services.predictor.model import PredictorModel
from services.predictor.selector import Selector, bank_for_model
from services.predictor.served import replay_take
from services.predictor.service import Predictor
from services.predictor.settings import PredictorSettings
from shared.recordings import write_take
from shared.schemas import GloveSample, HandAngles
from tests.predictor.conftest import FIXTURE

ROOT = Path(__file__).resolve().parents[2]


def cli(*args: str) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, "-m", "services.stack.cli", "predictor", "evaluate", *args]
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120, env=env)


def test_evaluate_model_scores_a_saved_model_without_training(
    tiny_model_path: Path, tmp_path: Path
) -> None:
    out = tmp_path / "m.json"
    res = cli("--model", str(tiny_model_path), "--test", str(FIXTURE / "003"),
              "--horizons", "20,60", "--json", str(out))  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert "served" in res.stdout and "model" in res.stdout
    report = json.loads(out.read_text())
    got = {(r["predictor"], r["horizon_ms"]) for r in report["results"]}
    assert got == {
        (p, h) for p in ("hold", "constant_velocity", "model", "served") for h in (20, 60)
    }
    assert report["model"]["people_seen"] == ["001", "002", "003"]
    assert "saw test people" in res.stderr  # in-sample, and it says so
    assert set(report["labels"]) >= {"model", "served"}
    for h in ("20", "60"):
        assert sum(report["served_counts"][h].values()) == next(
            r["n"]
            for r in report["results"]
            if r["predictor"] == "served" and r["horizon_ms"] == int(h)
        )


def test_evaluate_served_with_training(tmp_path: Path) -> None:
    from services.predictor.evaluate import evaluate

    report: dict[str, Any] = evaluate(
        [FIXTURE / "001", FIXTURE / "002"], [FIXTURE / "003"], signs="dynamic",
        horizons_ms=[20], predictors=["hold", "constant_velocity", "linear", "served"],
    )  # fmt: skip
    by = {r["predictor"]: r for r in report["results"]}
    assert by["served"]["n"] == by["hold"]["n"] > 0
    # without a learned model, served picks among hold, CV and Kalman
    assert set(report["served_counts"]["20"]) <= {
        "hold",
        "constant_velocity",
        "kalman",
        "blend",
        "mixed",
    }


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--model", "/nonexistent/m.pt", "--test", str(FIXTURE / "003")], "no such model file"),
        (["--train", "/nonexistent", "--test", str(FIXTURE / "003")], "no such file or folder"),
        (["--test", str(FIXTURE / "003")], "--train"),
    ],
)
def test_evaluate_says_what_is_wrong(args: list[str], needle: str) -> None:
    res = cli(*args)
    assert res.returncode == 2 and needle in res.stderr, res.stderr


def test_evaluate_refuses_a_one_row_take(tiny_model_path: Path, tmp_path: Path) -> None:
    write_take(tmp_path / "009" / "hello_seg00.csv", [0.0], np.zeros((1, 7)))
    res = cli("--model", str(tiny_model_path), "--test", str(tmp_path / "009"), "--signs", "all")
    assert res.returncode == 2
    assert "has 1 sample" in res.stderr and "full window of 20" in res.stderr


class _Bus:
    identity, instance = "predictor-served-test", "main"


async def test_the_service_publishes_what_served_scores(tiny_model_path: Path) -> None:
    """Stream one take through the service's handler and batch; compare with the replay."""
    model = PredictorModel.load(tiny_model_path)
    settings = PredictorSettings(model=tiny_model_path, horizon_ms=40.0)
    from services.predictor.engine import ModelBook

    p = Predictor(_Bus(), settings, ModelBook(model))  # type: ignore[arg-type]
    takes = load_takes([FIXTURE / "002"], "dynamic")
    bank = bank_for_model(model)
    sel = Selector(bank.names)
    live, offline = [], []
    seq0 = 0
    for a in takes.angles[:3]:
        for i, row in enumerate(a):
            s = GloveSample(
                glove="g", seq=seq0 + i, t_sense_ns=1, hand=HandAngles.from_array(row),
                source="replay",
            )  # fmt: skip
            await p.on_sample(s, {"glove": "g"})
            out = p.predict_pending()
            if i >= 19 and i < len(a) - 2:
                live.append(out[0][1].hand.as_array())
        served, _ = replay_take(sel, bank, model.normalizer, "g", a, 2)
        offline.append(model.normalizer.inverse(served))
        seq0 += len(a) + 100  # a gap between takes, as the replay has
    expect = np.concatenate(offline)
    from services.predictor.engine import to_message_range

    # The service computes every horizon in one float32 actor call, a batch of another shape
    # than the replay's: the learned candidate may differ in the sixth decimal of a degree.
    assert np.allclose(np.stack(live), to_message_range(expect), atol=1e-4)
