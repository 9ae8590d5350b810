"""What the predictor makes of its input, without a broker: a late sample is history (no
prediction, no gap), a short window after a gap is predicted, a gap is never bridged."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from services.predictor.engine import ModelBook
from services.predictor.model import PredictorModel
from services.predictor.service import Predictor
from services.predictor.settings import PredictorSettings
from shared.schemas import GloveSample, HandAngles, Prediction

T0 = 1_700_000_000_000_000_000


class Sink:
    """What the service needs of a bus: the predictions it publishes, kept."""

    identity, instance, site = "predictor", "main", "test"

    def __init__(self) -> None:
        self.got: list[Prediction] = []

    async def publish(self, _spec: Any, msg: Prediction, **_: str) -> bool:
        self.got.append(msg)
        return True


def sample(seq: int) -> GloveSample:
    thumb = 10.0 + 0.2 * seq  # a slow ramp
    hand = HandAngles(thumb=thumb, index=5, middle=5, ring=5, little=5, palm_x=3, palm_y=4)
    return GloveSample(glove="g", seq=seq, t_sense_ns=T0 + seq * 20_000_000, hand=hand,
                       source="replay")  # fmt: skip


def predictor(model_path: Path) -> tuple[Predictor, Sink]:
    sink = Sink()
    model = PredictorModel.load(model_path)
    p = Predictor(sink, PredictorSettings(model=model_path, horizon_ms=20.0), ModelBook(model))  # type: ignore[arg-type]
    return p, sink


async def test_a_late_sample_fills_the_window_and_is_not_predicted_from(
    tiny_model_path: Path,
) -> None:
    p, sink = predictor(tiny_model_path)
    for seq in range(25):
        if seq == 12:
            await p.on_late_sample(sample(seq), {"glove": "g"})  # past the age limit
        else:
            await p.on_sample(sample(seq), {"glove": "g"})
        await p.flush()
    assert 12 not in [m.seq for m in sink.got]  # nothing predicted from it
    assert [m.seq for m in sink.got] == [s for s in range(25) if s != 12]
    win = p.windows["g"]
    assert win.full and win.newest_seq == 24  # no gap: the window never started over
    assert np.allclose(win.array()[:, 0], [10.0 + 0.2 * s for s in range(5, 25)])


async def test_after_a_gap_one_sample_is_hold_last_then_the_short_window_is_predicted(
    tiny_model_path: Path,
) -> None:
    p, sink = predictor(tiny_model_path)
    for seq in [*range(25), *range(27, 32)]:  # 25 and 26 lost
        await p.on_sample(sample(seq), {"glove": "g"})
        await p.flush()
    by = {m.seq: m for m in sink.got}
    assert not by[0].points and by[0].horizon_ms == 0  # the first sample: hold-last
    assert by[1].points and by[24].points  # from two samples on: a trajectory
    assert not by[27].points and by[27].predictor == "hold"  # the gap: started over
    assert all(by[s].points for s in range(28, 32))  # a short window, predicted
    assert len(p.windows["g"]) == 5  # never bridged across the gap
