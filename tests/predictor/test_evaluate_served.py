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
from shared.recordings import write_take
from tests.predictor.conftest import FIXTURE
from tests.predictor.streamed import service_vs_replay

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


async def test_the_service_publishes_what_served_scores(tiny_model_path: Path) -> None:
    """Stream one take through the service's handler and batch; compare with the replay."""
    takes = load_takes([FIXTURE / "002"], "dynamic").angles[:3]
    live, expect, _ = await service_vs_replay(tiny_model_path, takes)
    # The service computes every horizon in one float32 actor call, a batch of another shape
    # than the replay's: the learned candidate may differ in the sixth decimal of a degree.
    assert np.allclose(live, expect, atol=1e-4)


def test_vs_hold_says_what_it_compares_with_one_sign_and_one_wording(
    tiny_model_path: Path, tmp_path: Path
) -> None:
    """Issue 17: 'vs hold +20 %' beside a better RMSE was unexplained. Each row says which
    figure it compares (normalized MSE, RMSE in degrees), 'below' / 'worse' in words, and a
    legend says why the two may disagree."""
    from services.predictor.evaluate import VS_HOLD_LEGEND, vs_hold

    assert vs_hold(0.8, 1.0) == "20.0 % below"
    assert vs_hold(1.2, 1.0) == "20.0 % worse"
    assert vs_hold(1.0, 1.0) == "same"
    out = tmp_path / "m.json"
    res = cli("--model", str(tiny_model_path), "--test", str(FIXTURE / "003"),
              "--horizons", "20,100", "--json", str(out))  # fmt: skip
    assert res.returncode == 0, res.stderr
    report = json.loads(out.read_text())
    assert VS_HOLD_LEGEND in res.stdout
    assert "+" not in "".join(line for line in res.stdout.splitlines() if "vs hold" in line)
    blocks = res.stdout.split("Table 2 — horizon ")[1:]
    assert len(blocks) == 2
    for block in blocks:
        h = int(block.split()[0])
        rows = {r["predictor"]: r for r in report["results"] if r["horizon_ms"] == h}
        header = next(line for line in block.splitlines() if line.startswith("Metric"))
        names = [n for n in header.split()[1:] if n not in ("paper", "(DDPG)")]
        mse_line = next(line for line in block.splitlines() if line.startswith("MSE vs hold"))
        rmse_line = next(line for line in block.splitlines() if line.startswith("RMSE° vs hold"))
        cells_mse = [c.strip() for c in _cells(mse_line)]
        cells_rmse = [c.strip() for c in _cells(rmse_line)]
        assert len(cells_mse) == len(cells_rmse) == len(names)
        for name, c_mse, c_rmse in zip(names, cells_mse, cells_rmse, strict=True):
            r, hold = rows[name], rows["hold"]
            assert c_mse == vs_hold(r["mse"]["overall"], hold["mse"]["overall"])
            assert c_rmse == vs_hold(r["rmse_deg"]["overall"], hold["rmse_deg"]["overall"])
            if name == "constant_velocity" and h == 20:  # the case, on this take
                assert "worse" in c_mse and "below" in c_rmse, (c_mse, c_rmse)
            if name == "hold":
                assert c_mse == c_rmse == "same"
            else:  # 'below' exactly when the figure is lower than hold's
                assert ("below" in c_mse) == (r["mse"]["overall"] < hold["mse"]["overall"])
                assert ("below" in c_rmse) == (
                    r["rmse_deg"]["overall"] < hold["rmse_deg"]["overall"]
                )


def _cells(line: str, label: int = 14, width: int = 18) -> list[str]:
    body = line[label:]
    return [body[i : i + width] for i in range(0, len(body), width)]
