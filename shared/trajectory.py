"""A predicted trajectory sampled at one instant: the one way every consumer does it.

A `Prediction` (v2) carries the hand at several future instants after its base sample. A
consumer samples it at the instant it needs: the twin at the moment it publishes, the page at
its frame time (its JavaScript mirrors this module: `services/twin_state/web/twin.js`), the
arm commander at command time plus its actuation latency. The polyline sampled is

    the newest real sample, at its sense time, then every predicted point after it

(points at or before the real sample are superseded by it). A prediction made from an older
sample than the newest real one (the sample reached the consumer before the prediction made
from it) is its predicted *motion* after that sample, applied from where the hand really is:
its points are shifted by the newest sample minus the trajectory's own value at the sample's
instant. Taking its points as they are would draw a kink — from the new sample back to a
path that started from an older one — and at a jump (a new take in a replay, a restart) a
swing back to where the hand was. Between two knots the angles are
interpolated linearly, the palm's two tilts on the circle (179° → −179° passes through 180°,
not 0°). Outside the knots the value is clamped to the nearest one for at most
`max_before_ns` / `max_after_ns` — never extrapolated beyond the last point — and farther out
the answer is None: the instant is too old or too far for what is known, and the consumer
falls back to its newest real sample (or to nothing).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from shared.schemas import GloveSample, HandAngles, Prediction

FloatArray = npt.NDArray[np.float64]
Knot = tuple[int, FloatArray]  # (instant, ns since the epoch; the seven angles in degrees)

# How far outside its knots a trajectory is held: the twin's `prediction_stale_ms` default.
MAX_BEFORE_NS = 200_000_000
MAX_AFTER_NS = 200_000_000
TILTS = (5, 6)  # palm_x, palm_y: angles on the circle
_LO = np.array([0.0, 0.0, 0.0, 0.0, 0.0, -180.0, -180.0])
_HI = np.array([45.0, 45.0, 45.0, 45.0, 45.0, 180.0, 180.0])


@dataclass(frozen=True)
class Sampled:
    """A sampled hand, and whether a predicted point took part in it."""

    hand: HandAngles
    predicted: bool


def knots(real: GloveSample | None, prediction: Prediction | None) -> list[tuple[int, FloatArray]]:
    """The polyline to sample: the real sample at its sense time, then the prediction's
    points after it (shifted onto the real sample when the prediction's base is older, see
    the module). A prediction of another glove than the real sample's is ignored."""
    out: list[Knot] = []
    t_real = -1
    if real is not None:
        t_real = real.t_sense_ns
        out.append((t_real, real.hand.as_array()))
        if prediction is not None and prediction.glove != real.glove:
            prediction = None
    if prediction is None:
        return out
    points = [(p.t_target_ns, p.hand.as_array()) for p in prediction.points]
    after = [(t, a) for t, a in points if t > t_real]
    if real is None or not after or prediction.t_sense_ns >= t_real:
        return out + after
    # An older base: the trajectory's own value at the real sample's instant (its first
    # point when the sample came sooner than one step after the base), then the shift.
    own = sample_knots(points, t_real, max_before_ns=t_real, max_after_ns=0)
    if own is None:
        return out
    shift = out[0][1] - own[0]
    shift[list(TILTS)] = wrap_deg(shift[list(TILTS)])
    return out + [(t, _bounded(a + shift)) for t, a in after]


def _bounded(a: FloatArray) -> FloatArray:
    """Inside the message bounds, the tilts wrapped."""
    out = a.copy()
    out[list(TILTS)] = wrap_deg(out[list(TILTS)])
    return np.clip(out, _LO, _HI)


def wrap_deg(x: FloatArray) -> FloatArray:
    """Angles into (−180°, 180°]."""
    y: FloatArray = 180.0 - np.mod(180.0 - x, 360.0)
    return y


def interpolate(a: FloatArray, b: FloatArray, f: float) -> FloatArray:
    """a + f·(b − a), the tilts the short way round the circle; inside the message bounds."""
    d = b - a
    tilts = list(TILTS)
    d[tilts] = wrap_deg(d[tilts])
    out: FloatArray = a + f * d
    out[tilts] = wrap_deg(out[tilts])
    return np.clip(out, _LO, _HI)


def sample_knots(
    points: Sequence[Knot],
    t_ns: int,
    *,
    max_before_ns: int = MAX_BEFORE_NS,
    max_after_ns: int = MAX_AFTER_NS,
) -> tuple[FloatArray, int] | None:
    """The angles at `t_ns` and the index of the knot on the right of its segment (0 when
    clamped before the first, the last when clamped after it); None when `t_ns` lies more
    than `max_before_ns` before the first knot or `max_after_ns` after the last."""
    if not points:
        return None
    t_first, first = points[0]
    t_last, last = points[-1]
    if t_ns <= t_first:
        return (first.copy(), 0) if t_first - t_ns <= max_before_ns else None
    if t_ns >= t_last:
        return (last.copy(), len(points) - 1) if t_ns - t_last <= max_after_ns else None
    i = next(i for i, (t, _) in enumerate(points) if t >= t_ns)
    (t0, a), (t1, b) = points[i - 1], points[i]
    return interpolate(a, b, (t_ns - t0) / (t1 - t0)), i


def sample_at(
    t_ns: int,
    real: GloveSample | None,
    prediction: Prediction | None,
    *,
    max_before_ns: int = MAX_BEFORE_NS,
    max_after_ns: int = MAX_AFTER_NS,
    polyline: Sequence[Knot] | None = None,
) -> Sampled | None:
    """The hand at `t_ns` from the newest real sample and the prediction (either may be
    None); None when the instant is too old or too far for both (see the module).
    `polyline`: `knots(real, prediction)` when the caller keeps it (a consumer sampling
    the same pair at many instants, as the twin does at every state)."""
    pts = knots(real, prediction) if polyline is None else polyline
    got = sample_knots(pts, t_ns, max_before_ns=max_before_ns, max_after_ns=max_after_ns)
    if got is None:
        return None
    angles, right = got
    predicted = real is None or right > 0  # a predicted knot bounds the segment used
    return Sampled(HandAngles.from_array(angles), predicted)
