"""From windows in degrees to predicted hands in degrees, batched per model (no I/O).

The window is shifted by whole turns so its newest roll lies in (−180°, 180°] (as in
training), normalized, passed through the model, mapped back, the roll wrapped to ±180° and
every angle clipped to the message's bounds.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import numpy.typing as npt

from services.predictor.data import ROLL, turns_to_centre, wrap_deg
from services.predictor.glove_norm import LEARNED, mapped, unmapped
from services.predictor.model import PredictorModel
from services.predictor.selector import CandidateBank
from shared.handmath import MinMaxNormalizer
from shared.logs import event

log = logging.getLogger("greentwin.predictor")
F64 = npt.NDArray[np.float64]
MSG_LO = np.array([0.0, 0.0, 0.0, 0.0, 0.0, -180.0, -180.0])
MSG_HI = np.array([45.0, 45.0, 45.0, 45.0, 45.0, 180.0, 180.0])


def to_message_range(hands_deg: F64) -> F64:
    out = hands_deg.copy()
    out[:, ROLL] = wrap_deg(out[:, ROLL])
    return np.clip(out, MSG_LO, MSG_HI)


def predict_deg(model: PredictorModel, windows_deg: F64, k: int) -> F64:
    """Windows (N, w, 7) in degrees → hands (N, 7) in degrees at k samples ahead."""
    win = windows_deg.copy()
    shift = turns_to_centre(win[:, -1, ROLL])
    win[:, :, ROLL] += shift[:, None]
    x = model.normalizer.transform(win)
    pred = model.normalizer.inverse(model.predict(x, k))
    pred[:, ROLL] -= shift
    return to_message_range(pred)


def candidates_deg(
    bank: CandidateBank,
    norm: MinMaxNormalizer,
    windows_deg: F64,
    k: int,
    maps: tuple[F64, F64] | None = None,
) -> F64:
    """Windows (N, w, 7) in degrees → every candidate's hand (C, N, 7) in degrees, in the
    windows' own (continuous-roll) frame, so a later sample of the same stream scores it.

    `maps` (scale, offset per glove, (N, 7) each; `glove_norm.py`): the learned candidates
    see each glove's window mapped into the training range and their hands are mapped back;
    the others see the window as it is."""
    win = windows_deg.copy()
    shift = turns_to_centre(win[:, -1, ROLL])
    win[:, :, ROLL] += shift[:, None]
    if maps is None:
        out = norm.inverse(bank.predict(norm.transform(win), k))
    else:
        out = np.empty((len(bank.names), *win[:, -1, :].shape))
        learned = [i for i, n in enumerate(bank.names) if n in LEARNED]
        plain = [i for i in range(len(bank.names)) if i not in learned]
        x = norm.transform(win)
        for i in plain:
            out[i] = norm.inverse(bank.fns[i](x, k))
        if learned:
            xm = norm.transform(mapped(win, *maps))
            for i in learned:
                out[i] = unmapped(norm.inverse(bank.fns[i](xm, k)), *maps)
    out[:, :, ROLL] -= shift[None, :]
    return out


def candidate_steps_deg(
    bank: CandidateBank,
    norm: MinMaxNormalizer,
    windows_deg: F64,
    ks: Sequence[int],
    maps: tuple[F64, F64] | None = None,
) -> F64:
    """`candidates_deg` at every horizon of `ks` at once: (K, C, N, 7) in degrees; `maps` as
    there (only the learned candidates see the mapped window, each horizon mapped back)."""
    win = windows_deg.copy()
    shift = turns_to_centre(win[:, -1, ROLL])
    win[:, :, ROLL] += shift[:, None]
    x = norm.transform(win)
    if maps is None:
        out = norm.inverse(bank.predict_steps(x, ks))
    else:
        learned = [i for i, n in enumerate(bank.names) if n in LEARNED]
        xm = norm.transform(mapped(win, *maps)) if learned else x
        per: list[F64] = []
        for i in range(len(bank.names)):
            one = bank.steps_of(i, xm if i in learned else x, ks)  # (K, N, 7)
            hand = norm.inverse(one)
            per.append(unmapped(hand, *maps) if i in learned else hand)
        out = np.stack(per, axis=1)
    out[..., ROLL] -= shift
    return out


class ModelBook:
    """The default model and per-user models (`<models_dir>/<user>.pt`), loaded once."""

    def __init__(self, default: PredictorModel, models_dir: Path | None = None) -> None:
        self.default = default
        self.models_dir = models_dir
        self._by_user: dict[str, PredictorModel | None] = {}

    def for_user(self, user: str | None) -> PredictorModel:
        if user is None or self.models_dir is None:
            return self.default
        if user not in self._by_user:
            path = self.models_dir / f"{user}.pt"
            model = None
            if path.is_file():
                try:
                    model = PredictorModel.load(path)
                    event(log, logging.INFO, "user_model_loaded", user=user, path=str(path))
                except Exception as exc:  # a broken file must not stop the service
                    event(log, logging.WARNING, "user_model_bad", user=user, error=str(exc))
            self._by_user[user] = model
        return self._by_user[user] or self.default

    def models(self) -> Sequence[PredictorModel]:
        return [self.default, *(m for m in self._by_user.values() if m is not None)]
