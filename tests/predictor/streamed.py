"""Takes streamed through the predictor service beside their offline replay: the tests that
check the service publishes what `served` (or `served_norm`) scores."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import numpy.typing as npt

from services.predictor.engine import ModelBook, to_message_range
from services.predictor.glove_norm import GloveNormalizer, reference_of
from services.predictor.model import PredictorModel
from services.predictor.selector import Selector, bank_for_model
from services.predictor.served import replay_take
from services.predictor.service import Predictor
from services.predictor.settings import PredictorSettings
from shared.schemas import GloveSample, HandAngles, Prediction

F64 = npt.NDArray[np.float64]


class _Bus:
    identity, instance = "predictor-streamed-test", "main"


async def service_vs_replay(
    model_path: Path,
    takes: Sequence[F64],
    *,
    glove_norm: bool = False,
    on_prediction: Callable[[Prediction], None] | None = None,
) -> tuple[F64, F64, Predictor]:
    """Each take sample by sample through the service's handler and batch (a gap of 100 seqs
    between takes, as the replay leaves) and through the replay of the service's selector
    (with a GloveNormalizer from the model's reference when `glove_norm`): the headline hands
    the service published from full windows but the last two, the replay's for the same
    windows (both in the message's range), and the service."""
    model = PredictorModel.load(model_path)
    settings = PredictorSettings(model=model_path, horizon_ms=40.0, glove_norm=glove_norm)
    p = Predictor(_Bus(), settings, ModelBook(model))  # type: ignore[arg-type]
    bank = bank_for_model(model)
    sel = Selector(bank.names)
    ref = reference_of(model.provenance) if glove_norm else None
    assert ref is not None or not glove_norm, "the model file has no glove reference"
    gn = GloveNormalizer(ref) if ref is not None else None
    live: list[F64] = []
    offline: list[F64] = []
    seq0 = 0
    for a in takes:
        for i, row in enumerate(a):
            s = GloveSample(
                glove="g", seq=seq0 + i, t_sense_ns=1, hand=HandAngles.from_array(row),
                source="replay",
            )  # fmt: skip
            await p.on_sample(s, {"glove": "g"})
            out = p.predict_pending()
            if 19 <= i < len(a) - 2:
                live.append(out[0][1].hand.as_array())
                if on_prediction is not None:
                    on_prediction(out[0][1])
        served, _ = replay_take(sel, bank, model.normalizer, "g", a, 2, glove_norm=gn)
        offline.append(model.normalizer.inverse(served))
        seq0 += len(a) + 100
    return np.stack(live), to_message_range(np.concatenate(offline)), p
