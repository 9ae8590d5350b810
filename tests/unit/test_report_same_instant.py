"""The report's same-instant section from hand-made raw files (the probe's recorder format and
the page's record): known lags give known errors; an in-sample run and a starved one say so."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from services.latency_probe.recorder import Recorder
from services.stack.machine import LOOP_LAG_P99_MS
from services.stack.out_of_sample import DEFAULT_MODEL, verdict
from services.stack.report import markdown, summarize
from shared.recordings import write_take
from shared.schemas import ARM_JOINTS

T0_MS = 1.7e12
N = 300
SLOPE = 0.005  # °/ms on the index finger


def hand(t_ms: float) -> list[float]:
    return [5.0, 5.0 + SLOPE * (t_ms - T0_MS), 5.0, 5.0, 5.0, 10.0, 20.0]


def make_run(out: Path, *, browser: bool) -> None:
    take = out / "rec" / "016" / "hello_seg00.csv"
    write_take(take, np.arange(N) * 20.0, np.zeros((N, 7)))
    rec = Recorder(out / "raw")
    for i in range(N):  # the truth: the probe's "true" rows, every 20 ms
        t = T0_MS + 20.0 * i
        rec.row("trajectory", "true", int(t * 1e6), "glove1", i, *hand(t))
    for t in np.arange(T0_MS + 500, T0_MS + 5500, 16.7):  # the twin showed 10 ms behind
        rec.row(
            "shown", "twin_state", int(t * 1e6), "glove1", 1, "derived",
            *hand(t - 10.0), *hand(t - 30.0),
        )  # fmt: skip
    for i in range(25, 275):  # the arm acted on the sample 2 before, every command
        rec.row(
            "arm_commands", int((T0_MS + 20.0 * i) * 1e6), "arm1", i, "glove", "", "glove1",
            i - 2, *([0.0] * 6), *([None] * 12),
        )  # fmt: skip
    rec.close()
    if browser:
        frames = [
            {"t_ms": float(t), "shown": hand(t - 5.0), "raw": hand(t - 30.0)}
            for t in np.arange(T0_MS + 500, T0_MS + 5500, 33.3)
        ]
        frames.append({"t_ms": T0_MS + 600.0, "shown": None, "raw": hand(T0_MS)})  # left out
        (out / "raw" / "page_shown.json").write_text(json.dumps(frames))
    seen = [f"{i:03d}" for i in range(1, 21)]  # as default.pt: it saw 016 too
    info = {
        "scenario": "edge",
        "duration_s": 6.0,
        "recording": str(take),
        "speed": 1.0,
        "delay_model": "edge",
        "emulated_one_way_mean_ms": {"up": 20.74, "down": 20.74},
        "in_order_mean_ms": 21.4,
        "services": {},
        "browser": "headless chromium (…)" if browser else "off (--no-browser)",
        "page_shown": "300 frames" if browser else "not reported: no browser (--browser)",
        "signs": "all",
        "predictor_model": str(DEFAULT_MODEL),
        "provenance": {"model": {"kind": "ddpg"}, **verdict(seen, ["016"])},
        "machine": {
            "cores": 2,
            "load_start": [3.0, 2.0, 1.0],
            "load_end": [6.0, 3.0, 1.5],
            "load1_max": 6.0,
            "loop_lag": {"n": 500.0, "p50_ms": 2.0, "p99_ms": 2 * LOOP_LAG_P99_MS, "max_ms": 80},
            "processes": {},
        },
    }
    (out / "run").mkdir(parents=True)
    (out / "run" / "experiment.json").write_text(json.dumps(info))


def test_every_consumer_against_the_truth_at_the_same_instant(tmp_path: Path) -> None:
    make_run(tmp_path, browser=True)
    s = summarize(tmp_path, warmup_s=0.0)
    assert s["scenario"] == "edge" and s["duration_s"] == 6.0
    assert s["model"]["path"] == str(DEFAULT_MODEL) and s["model"]["in_sample"] is True
    assert s["model"]["people_seen"][-1] == "020"
    by = {c["consumer"]: c for c in s["same_instant"]}
    assert list(by) == ["twin_state", "page", "arm_commander"]
    twin, page, arm = by["twin_state"], by["page"], by["arm_commander"]
    assert twin["raw"]["rmse_deg_by_joint"]["index"] == pytest.approx(SLOPE * 30.0, rel=1e-3)
    assert twin["shown"]["rmse_deg_by_joint"]["index"] == pytest.approx(SLOPE * 10.0, rel=1e-3)
    assert twin["shown_vs_raw"] == pytest.approx(1 / 9, rel=1e-2)
    assert page["shown"]["rmse_deg_by_joint"]["index"] == pytest.approx(SLOPE * 5.0, rel=1e-3)
    assert page["n"] == page["frames_read"] - 1  # the frame that showed nothing is left out
    # the arm: it acted on a sample 40 ms old and reaches it 15 ms (the servo) later
    assert arm["aim_from"] == "derived" and arm["n"] == 250
    assert arm["shown_vs_raw"] == pytest.approx(1.0)
    assert arm["shown"]["rmse_deg"] > 0
    md = markdown(s, [])
    assert "## Same-instant error" in md and "| the 3D page (every frame it reported) |" in md
    assert "IN-SAMPLE" in md and "WARNING: in-sample" in md
    assert s["starved"]["starved"] and any("not the network" in w for w in s["warnings"])
    assert "## The machine" in md and "load average 3.00 / 2.00 / 1.00 at the start" in md


def test_without_a_browser_there_is_no_page_and_without_a_record_it_is_not_reported(
    tmp_path: Path,
) -> None:
    make_run(tmp_path / "a", browser=False)
    s = summarize(tmp_path / "a", warmup_s=0.0)
    assert [c["consumer"] for c in s["same_instant"]] == ["twin_state", "arm_commander"]
    make_run(tmp_path / "b", browser=True)
    (tmp_path / "b" / "raw" / "page_shown.json").unlink()
    info = json.loads((tmp_path / "b" / "run" / "experiment.json").read_text())
    info["page_shown"] = "not reported: the page keeps no window.greentwin.shown record"
    (tmp_path / "b" / "run" / "experiment.json").write_text(json.dumps(info))
    page = summarize(tmp_path / "b", warmup_s=0.0)["same_instant"][1]
    assert page["consumer"] == "page" and page["shown"] is None and page["n"] == 0
    assert "window.greentwin.shown" in page["not_reported"]


def test_arm_commands_name_every_joint_column() -> None:
    from services.latency_probe.recorder import FILES

    cols = FILES["arm_commands"]
    assert all(f"aim_{j}" in cols and f"raw_{j}" in cols for j in ARM_JOINTS)
