"""Per-glove normalization (services/predictor/glove_norm.py): a glove's range onto the
training people's, for the learned candidates only; the service does what the replay scores."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from services.predictor.data import load_takes
from services.predictor.engine import candidates_deg
from services.predictor.glove_norm import (
    GloveNormalizer,
    Reference,
    ServiceNorms,
    reference_for,
    reference_of,
)
from services.predictor.model import PredictorModel
from services.predictor.selector import bank_for_model
from tests.predictor.conftest import FIXTURE
from tests.predictor.streamed import service_vs_replay

REF = Reference(
    lo=np.array([10.0, 10.0, 10.0, 10.0, 10.0, -30.0, -10.0]),
    hi=np.array([30.0, 30.0, 30.0, 30.0, 30.0, 140.0, 80.0]),
)


def stream(n: int, lo: float, hi: float, seed: int = 0) -> np.ndarray:
    """n samples whose fingers move evenly over [lo, hi] (palm still)."""
    rng = np.random.default_rng(seed)
    a = np.zeros((n, 7))
    a[:, :5] = rng.uniform(lo, hi, (n, 5))
    a[:, 5:] = [20.0, 30.0]
    return a


def feed(gn: GloveNormalizer, glove: str, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    for row in a:
        gn.observe(glove, row)
    s, o = gn.maps([glove])
    return s[0], o[0]


def test_a_glove_like_the_training_people_keeps_about_the_identity() -> None:
    gn = GloveNormalizer(REF)
    # the reference's q5..q95 is 10..30: a glove spread over 8.9..31.1 has that q5/q95
    scale, offset = feed(gn, "g", stream(6000, 8.9, 31.1))
    x = np.array([12.0, 20.0, 28.0, 15.0, 25.0, 20.0, 30.0])
    assert np.allclose(x * scale + offset, x, atol=1.0)
    assert np.allclose(scale[5:], 1.0) and np.allclose(offset[5:], 0.0)  # the palm: untouched


def test_a_glove_with_other_ranges_is_mapped_into_the_training_range() -> None:
    gn = GloveNormalizer(REF)
    true = stream(9000, 8.9, 31.1, seed=1)
    other = true.copy()
    other[:, :5] = 0.5 * true[:, :5] + 12.0  # a glove reading half the span, offset
    scale, offset = feed(gn, "g", other)
    back = other * scale + offset
    assert np.allclose(back[:, :5], true[:, :5], atol=1.5)  # its own range → the training one
    assert np.allclose(gn.maps(["g"])[0][0, :5], 2.0, atol=0.15)
    # and back: inverse of forward is the identity
    assert np.allclose((back - offset) / scale, other)


def test_warm_up_starts_at_the_identity_and_moves_with_evidence() -> None:
    gn = GloveNormalizer(REF, prior=500.0)
    s, o = gn.maps(["new"])  # never seen
    assert np.all(s == 1.0) and np.all(o == 0.0)
    narrow = stream(3000, 20.0, 25.0, seed=2)
    s10, _ = feed(gn, "g", narrow[:10])
    s_all, _ = feed(gn, "g", narrow[10:])
    assert np.allclose(s10[:5], 1.0, atol=0.1)  # 10 samples against 500 prior ones
    assert np.all(s_all[:5] > 2.0)  # the glove's own (narrow) range took over
    # a still glove is not stretched without bound: min_span × the reference span
    gs = GloveNormalizer(REF, min_span=0.3)
    s_still, _ = feed(gs, "still", np.tile([[20.0] * 5 + [0.0, 0.0]], (6000, 1)))
    assert np.all(s_still[:5] <= 1 / 0.3 + 1e-9)


def test_the_window_forgets_an_old_range() -> None:
    gn = GloveNormalizer(REF, halflife=500.0)
    feed(gn, "g", stream(3000, 0.0, 45.0))
    s_wide, _ = feed(gn, "g", stream(20, 0.0, 45.0))
    s_after, _ = feed(gn, "g", stream(5000, 15.0, 25.0, seed=3))  # ten half-lives later
    assert np.all(s_wide[:5] < 0.6) and np.all(s_after[:5] > 1.5)


def test_calibrated_gloves_are_not_remapped_and_memory_is_bounded() -> None:
    gn = GloveNormalizer(REF, max_gloves=3)
    other = stream(2000, 30.0, 40.0)
    feed(gn, "cal", other)
    gn.observe("cal", other[0], calibrated=True)  # glove_ingest applied a profile
    s, o = gn.maps(["cal"])
    assert np.all(s == 1.0) and np.all(o == 0.0)
    for g in ("a", "b", "c", "d"):
        gn.observe(g, other[0])
    assert len(gn) == 3


def test_only_the_learned_candidates_see_the_map(tiny_model_path: Path) -> None:
    model = PredictorModel.load(tiny_model_path)
    bank = bank_for_model(model)
    a = load_takes([FIXTURE / "002"], "dynamic").angles[0]
    win = np.stack([a[i - 19 : i + 1] for i in range(19, 60)])
    scale = np.tile([0.5, 2.0, 1.5, 1.0, 0.8, 1.0, 1.0], (len(win), 1))
    offset = np.tile([3.0, -10.0, 2.0, 0.0, 4.0, 0.0, 0.0], (len(win), 1))
    plain = candidates_deg(bank, model.normalizer, win, 2)
    mapped = candidates_deg(bank, model.normalizer, win, 2, (scale, offset))
    for i, name in enumerate(bank.names):
        same = np.allclose(plain[i], mapped[i])
        assert same == (name not in ("ridge", "learned")), name
    ident = candidates_deg(bank, model.normalizer, win, 2, (np.ones_like(scale), 0 * offset))
    assert np.allclose(ident, plain)


def test_references_come_from_the_model_file(tiny_model_path: Path) -> None:
    model = PredictorModel.load(tiny_model_path)
    ref = reference_of(model.provenance)  # train writes the fit people's
    assert ref is not None and np.all(ref.hi > ref.lo)
    ts = load_takes([FIXTURE], "all")
    again = reference_for(ts, model.provenance["fit_users"])
    assert np.allclose(again.lo, ref.lo) and np.allclose(again.hi, ref.hi)
    # a model file without one is served without per-glove normalization
    model.provenance.pop("glove_reference")
    assert ServiceNorms(True).maps(model, ["g"]) is None
    for shipped in ("default", "people_001-015", "direct_people_001-015"):
        path = Path(__file__).resolve().parents[2] / f"services/predictor/models/{shipped}.pt"
        assert reference_of(PredictorModel.load(path).provenance) is not None, shipped


@pytest.mark.parametrize("shift", [False, True])
async def test_the_service_serves_what_served_norm_scores(
    tiny_model_path: Path, shift: bool
) -> None:
    """One person's takes through the service's handler with glove_norm on, against the
    replay with a GloveNormalizer (also for a glove with other finger ranges)."""
    takes = load_takes([FIXTURE / "002"], "dynamic").angles[:3]
    if shift:
        takes = [np.column_stack([0.5 * a[:, :5] + 10.0, a[:, 5:]]) for a in takes]
    live, expect, p = await service_vs_replay(tiny_model_path, takes, glove_norm=True)
    assert np.allclose(live, expect, atol=1e-6)
    maps = p.glove_norms.maps(p.book.default, ["g"])
    assert maps is not None
    if shift:
        assert np.all(maps[0][0, :5] > 1.05)  # the half-span glove: being stretched back (warm-up)


def test_the_reference_command_and_served_norm_in_evaluate(
    tiny_model_path: Path, tmp_path: Path
) -> None:
    import json
    import os
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[2]
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}

    def cli(*args: str) -> subprocess.CompletedProcess[str]:
        cmd = [sys.executable, "-m", "services.stack.cli", "predictor", *args]
        return subprocess.run(cmd, cwd=root, capture_output=True, text=True, timeout=300, env=env)

    old = PredictorModel.load(tiny_model_path)
    old.provenance.pop("glove_reference")
    bare = tmp_path / "bare.pt"
    old.save(bare)
    res = cli("reference", "--model", str(bare), "--data", str(FIXTURE))
    assert res.returncode == 0, res.stderr
    assert "glove reference of" in res.stdout
    assert reference_of(PredictorModel.load(bare).provenance) is not None
    out = tmp_path / "r.json"
    res = cli("evaluate", "--model", str(bare), "--test", str(FIXTURE / "003"),
              "--horizons", "20", "--predictors", "hold,served,served_norm",
              "--json", str(out))  # fmt: skip
    assert res.returncode == 0, res.stderr
    report = json.loads(out.read_text())
    assert {r["predictor"] for r in report["results"]} == {"hold", "served", "served_norm"}
    assert "normalized per glove" in report["labels"]["served_norm"]
    assert report["served_norm_counts"]["20"]


def test_the_trajectory_path_maps_the_learned_candidates_at_every_step(
    tiny_model_path: Path,
) -> None:
    """`candidate_steps_deg` with maps is `candidates_deg` with maps at each horizon."""
    from services.predictor.engine import candidate_steps_deg

    model = PredictorModel.load(tiny_model_path)
    bank = bank_for_model(model)
    a = load_takes([FIXTURE / "002"], "dynamic").angles[0]
    win = np.stack([a[i - 19 : i + 1] for i in range(19, 40)])
    scale = np.tile([0.5, 2.0, 1.5, 1.0, 0.8, 1.0, 1.0], (len(win), 1))
    offset = np.tile([3.0, -10.0, 2.0, 0.0, 4.0, 0.0, 0.0], (len(win), 1))
    ks = tuple(sorted(model.horizons))
    steps = candidate_steps_deg(bank, model.normalizer, win, ks, (scale, offset))
    plain = candidate_steps_deg(bank, model.normalizer, win, ks)
    for i, k in enumerate(ks):
        one = candidates_deg(bank, model.normalizer, win, k, (scale, offset))
        assert np.allclose(steps[i], one, atol=1e-3)  # one float32 actor call vs one per k
    learned = [i for i, n in enumerate(bank.names) if n in ("ridge", "learned")]
    plain_i = [i for i in range(len(bank.names)) if i not in learned]
    assert np.allclose(steps[:, plain_i], plain[:, plain_i])
    assert not np.allclose(steps[:, learned], plain[:, learned])
