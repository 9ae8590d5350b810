"""Glove samples and predicted trajectories: the seven hand angles of the paper (section 4.4)."""

from __future__ import annotations

from typing import Annotated, Literal, Self

import numpy as np
import numpy.typing as npt
from pydantic import Field, model_validator

from shared.schemas._base import SCHEMA_VERSION, Hops, Ident, Message, Seq, TimestampNs

JOINTS: tuple[str, ...] = ("thumb", "index", "middle", "ring", "little", "palm_x", "palm_y")
FINGERS: tuple[str, ...] = JOINTS[:5]

FingerDeg = Annotated[float, Field(ge=0.0, le=45.0, description="finger flexion angle FA, degrees")]
TiltDeg = Annotated[float, Field(ge=-180.0, le=180.0, description="palm tilt, degrees")]
FingerIndex = Annotated[int, Field(ge=500, le=2500, description="raw finger inclination FI")]


class HandAngles(Message):
    """The seven angles θ1..θ7: five finger flexions and the palm's roll (x) and pitch (y)."""

    thumb: FingerDeg
    index: FingerDeg
    middle: FingerDeg
    ring: FingerDeg
    little: FingerDeg
    palm_x: TiltDeg
    palm_y: TiltDeg

    def as_array(self) -> npt.NDArray[np.float64]:
        return np.array([getattr(self, j) for j in JOINTS], dtype=np.float64)

    @classmethod
    def from_array(cls, values: npt.ArrayLike) -> HandAngles:
        arr = np.asarray(values, dtype=np.float64).reshape(-1)
        if arr.shape != (len(JOINTS),):
            raise ValueError(f"expected {len(JOINTS)} angles, got shape {arr.shape}")
        return cls(**{j: float(x) for j, x in zip(JOINTS, arr, strict=True)})


class GloveSample(Message):
    """One 50 Hz reading of the glove, as glove_ingest publishes it."""

    v: Literal[1] = SCHEMA_VERSION
    glove: Ident
    seq: Seq
    t_sense_ns: TimestampNs = Field(description="when the glove sensed it, glove's clock")
    hand: HandAngles
    fi: tuple[FingerIndex, FingerIndex, FingerIndex, FingerIndex, FingerIndex] | None = Field(
        default=None, description="raw FI of the five sliding resistors, when the glove sent them"
    )
    user: Ident | None = Field(default=None, description="calibration profile applied")
    source: Literal["serial", "replay", "synthetic"]
    hops: Hops = ()


PREDICTION_VERSION: Literal[2] = 2
MAX_TRAJECTORY_POINTS = 100  # 2 s at one point per 20 ms sample, the horizon's upper bound


class TrajectoryPoint(Message):
    """One instant of a predicted trajectory: the hand expected at `t_target_ns`."""

    t_target_ns: TimestampNs = Field(description="the instant this hand is predicted for")
    hand: HandAngles


class Prediction(Message):
    """The predictor's trajectory of the hand after the sample `seq` (v2).

    `points` holds the predicted hand at every horizon the model serves, in time order, up
    to its longest; each consumer samples it at its own instant (`shared/trajectory.py`),
    with the newest real sample as the trajectory's start. `horizon_ms`, `t_target_ns` and
    `hand` are the headline point (the horizon from the latency probe): one of the points,
    or, before the predictor has a full window, the newest sample itself with horizon 0 and
    no points. v1 (one hand at one instant) is refused: docs/decisions.md.
    """

    v: Literal[2] = PREDICTION_VERSION
    glove: Ident
    seq: Seq = Field(description="seq of the newest sample the prediction used (its base)")
    t_sense_ns: TimestampNs = Field(description="t_sense_ns of that sample")
    horizon_ms: Annotated[float, Field(ge=0.0, le=2000.0)] = Field(
        description="the headline horizon (from the latency probe)"
    )
    t_target_ns: TimestampNs = Field(description="the headline point's instant")
    hand: HandAngles = Field(description="the headline point's hand")
    points: Annotated[tuple[TrajectoryPoint, ...], Field(max_length=MAX_TRAJECTORY_POINTS)] = Field(
        default=(),
        description="the trajectory: strictly later instants, all after t_sense_ns",
    )
    predictor: Annotated[str, Field(min_length=1, max_length=64)]
    real: HandAngles | None = Field(
        default=None,
        description="the hand of the sample `seq` itself: a consumer that takes predictions "
        "only (the twin's `sample_input=fallback`) still knows the real hand",
    )
    hops: Hops = ()

    @model_validator(mode="after")
    def _trajectory(self) -> Self:
        t = self.t_sense_ns
        for p in self.points:
            if p.t_target_ns <= t:
                raise ValueError("points must be in strictly increasing time after t_sense_ns")
            t = p.t_target_ns
        if not self.points:
            if self.horizon_ms != 0.0 or self.t_target_ns != self.t_sense_ns:
                raise ValueError(
                    "without points a prediction is hold-last: horizon 0 at t_sense_ns"
                )
        elif not any(
            p.t_target_ns == self.t_target_ns and p.hand == self.hand for p in self.points
        ):
            raise ValueError("the headline (t_target_ns, hand) must be one of the points")
        return self
