"""Per-glove normalization: a glove's angles mapped into the model's training range (pure numpy).

The learned candidates (the model and its ridge) were fitted on the training people's angles.
A glove whose sensors span other ranges (no calibration profile, another build of glove) would
give them windows outside what they saw. Per joint, an affine map `a ↦ a·scale + offset` takes
the glove's range onto the training people's typical range before the model and back after
(the non-learned candidates never see it).

- **The reference** (`Reference`): the training people's range, per joint: the median over the
  people of each person's `q_lo`/`q_hi` quantiles (5 % / 95 %), so that a glove like the
  training people's maps to about the identity; kept in the model file's provenance
  (`glove_reference`, written by `train`, added to an older file by `greentwin predictor
  reference`); a model without one is served without per-glove normalization.
- **With a calibration profile** (`GloveSample.user` set: glove_ingest applied the user's
  open/closed calibration), the fingers are already in the calibrated 0–45° the training data
  is in: the map is the identity.
- **Otherwise, the observed range**: per joint a histogram of the glove's angles (1° bins over
  the message bounds) whose weights decay with a half-life of `halflife` samples (bounded
  memory, a window that forgets), its `q_lo`/`q_hi` quantiles recomputed every `every` samples.
  **Warm-up**: the histogram starts with `prior` pseudo-samples spread over the reference
  range, decaying like any other, so a new glove starts at the identity and moves to its own
  range as it shows one. An observed span below `min_span` × the reference's is widened to it
  (a still glove is not stretched without bound).

Which joints: `joints` (default the five fingers, the sensors whose range depends on the glove
and its calibration; the palm angles come from the IMU in physical degrees).
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from services.predictor.data import ROLL, TakeSet, wrap_deg
from shared.schemas import FINGERS, JOINTS

F64 = npt.NDArray[np.float64]
# The bins cover what a message can carry (fingers 0–45°, palm ±180°) plus the recentred roll's
# half turn either side.
BIN_LO = np.array([0.0, 0.0, 0.0, 0.0, 0.0, -360.0, -180.0])
BIN_HI = np.array([45.0, 45.0, 45.0, 45.0, 45.0, 360.0, 180.0])
BIN_DEG = 1.0
Q_LO, Q_HI = 0.05, 0.95


@dataclass(frozen=True)
class Reference:
    """The training people's range per joint (degrees), at quantiles `q`."""

    lo: F64
    hi: F64
    q: tuple[float, float] = (Q_LO, Q_HI)
    source: str = "people"

    def to_dict(self) -> dict[str, Any]:
        return {
            "q": list(self.q),
            "lo": dict(zip(JOINTS, map(float, self.lo), strict=True)),
            "hi": dict(zip(JOINTS, map(float, self.hi), strict=True)),
            "source": self.source,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Reference:
        lo = np.array([float(d["lo"][j]) for j in JOINTS])
        hi = np.array([float(d["hi"][j]) for j in JOINTS])
        q = d.get("q", (Q_LO, Q_HI))
        return cls(lo, hi, (float(q[0]), float(q[1])), str(d.get("source", "people")))


def fit_reference(
    people: Mapping[str, Sequence[F64]], q: tuple[float, float] = (Q_LO, Q_HI)
) -> Reference:
    """The median over people of each person's quantiles (takes in degrees, recentred)."""
    if not people:
        raise ValueError("no people to fit a reference on")
    qs = np.stack([np.quantile(np.concatenate(list(t)), q, axis=0) for t in people.values()])
    return Reference(np.median(qs[:, 0], axis=0), np.median(qs[:, 1], axis=0), q)


def reference_for(ts: TakeSet, users: Sequence[str] | None = None) -> Reference:
    """The reference of some people's takes (default: every person of the set)."""
    keep = set(users) if users is not None else set(ts.users)
    people: dict[str, list[F64]] = {}
    for take, a in zip(ts.takes, ts.angles, strict=True):
        if take.user in keep:
            people.setdefault(take.user, []).append(a)
    return fit_reference(people)


def reference_of(provenance: Mapping[str, Any]) -> Reference | None:
    """A model's reference (its provenance's `glove_reference`), or None: a model file made
    before per-glove normalization has none (`greentwin predictor reference` adds it)."""
    got = provenance.get("glove_reference")
    return Reference.from_dict(got) if got else None


class GloveRange:
    """One glove's decaying histogram of angles → its affine map onto the reference."""

    def __init__(
        self,
        ref: Reference,
        joints: npt.NDArray[np.intp],
        *,
        halflife: float,
        prior: float,
        every: int,
        min_span: float,
    ) -> None:
        self.ref = ref
        self.joints = joints
        self.every = every
        self.min_span = min_span
        lo, hi = BIN_LO[joints], BIN_HI[joints]
        self.n_bins = np.ceil((hi - lo) / BIN_DEG).astype(np.intp)
        self.lo = lo
        width = int(self.n_bins.max())
        self.hist = np.zeros((len(joints), width))
        self.growth = 0.5 ** (-1.0 / halflife)  # weights grow instead of old ones decaying
        self.inc = 1.0
        self.n = 0
        # warm-up: `prior` pseudo-samples spread evenly over the reference range
        for r, j in enumerate(joints):
            a, b = self._bin(r, ref.lo[j]), self._bin(r, ref.hi[j])
            self.hist[r, a : b + 1] += prior / (b - a + 1)
        self.scale = np.ones(len(JOINTS))
        self.offset = np.zeros(len(JOINTS))
        self._refresh()

    def _bin(self, r: int, x: float) -> int:
        return int(np.clip((x - self.lo[r]) // BIN_DEG, 0, self.n_bins[r] - 1))

    def observe(self, angles: F64) -> None:
        """One sample (7,) in degrees (the roll as a message carries it, within ±180°)."""
        a = np.asarray(angles, np.float64).copy()
        a[ROLL] = wrap_deg(a[ROLL])
        x = a[self.joints]
        idx = np.clip(((x - self.lo) // BIN_DEG).astype(np.intp), 0, self.n_bins - 1)
        self.hist[np.arange(len(self.joints)), idx] += self.inc
        self.inc *= self.growth
        if self.inc > 1e100:  # rescale before the weights overflow (same proportions)
            self.hist /= self.inc
            self.inc = 1.0
        self.n += 1
        if self.n % self.every == 0:
            self._refresh()

    def quantiles(self) -> tuple[F64, F64]:
        """The glove's q_lo / q_hi per mapped joint (degrees), interpolated within bins."""
        cum = np.cumsum(self.hist, axis=1)
        total = cum[:, -1:]
        out = []
        for q in self.ref.q:
            target = q * total
            i = np.argmax(cum >= target, axis=1)
            rows = np.arange(len(self.joints))
            before = np.where(i > 0, cum[rows, np.maximum(i - 1, 0)], 0.0)
            inside = self.hist[rows, i]
            frac = np.where(inside > 0, (target[:, 0] - before) / np.maximum(inside, 1e-300), 0.5)
            out.append(self.lo + (i + np.clip(frac, 0.0, 1.0)) * BIN_DEG)
        return out[0], out[1]

    def _refresh(self) -> None:
        q_lo, q_hi = self.quantiles()
        r_lo, r_hi = self.ref.lo[self.joints], self.ref.hi[self.joints]
        r_span = r_hi - r_lo
        span = q_hi - q_lo
        short = span < self.min_span * r_span
        mid = (q_lo + q_hi) / 2.0
        span = np.where(short, self.min_span * r_span, span)
        q_lo = np.where(short, mid - span / 2.0, q_lo)
        scale = r_span / span
        self.scale[self.joints] = scale
        self.offset[self.joints] = r_lo - q_lo * scale

    def forward(self, x: F64) -> F64:
        """Degrees of this glove (…, 7) → degrees in the reference's range."""
        out: F64 = np.asarray(x, np.float64) * self.scale + self.offset
        return out

    def inverse(self, y: F64) -> F64:
        out: F64 = (np.asarray(y, np.float64) - self.offset) / self.scale
        return out


class GloveNormalizer:
    """Every glove's map (bounded: the least recently seen glove is forgotten past
    `max_gloves`)."""

    def __init__(
        self,
        ref: Reference,
        *,
        joints: Sequence[str] = FINGERS,
        halflife: float = 3000.0,
        prior: float = 500.0,
        every: int = 25,
        min_span: float = 0.3,
        max_gloves: int = 100_000,
    ) -> None:
        unknown = set(joints) - set(JOINTS)
        if unknown:
            raise ValueError(f"unknown joints: {sorted(unknown)}")
        self.ref = ref
        self.joints = np.array([JOINTS.index(j) for j in joints], dtype=np.intp)
        self.kw = dict(halflife=halflife, prior=prior, every=every, min_span=min_span)
        self.max_gloves = max_gloves
        self._gloves: OrderedDict[str, GloveRange] = OrderedDict()
        self.calibrated: set[str] = set()

    def _get(self, glove: str) -> GloveRange:
        g = self._gloves.get(glove)
        if g is None:
            if len(self._gloves) >= self.max_gloves:
                self._gloves.popitem(last=False)
            g = self._gloves[glove] = GloveRange(self.ref, self.joints, **self.kw)  # type: ignore[arg-type]
        else:
            self._gloves.move_to_end(glove)
        return g

    def observe(self, glove: str, angles: F64, *, calibrated: bool = False) -> None:
        """A sample of the glove (7,) in degrees; `calibrated`: a calibration profile was
        applied to it (its fingers are in the training data's calibrated range)."""
        if calibrated:
            self.calibrated.add(glove)
            self._gloves.pop(glove, None)
            return
        self.calibrated.discard(glove)
        self._get(glove).observe(angles)

    def maps(self, gloves: Sequence[str]) -> tuple[F64, F64]:
        """scale, offset (N, 7) of each glove (the identity for a calibrated or unseen one)."""
        scale = np.ones((len(gloves), len(JOINTS)))
        offset = np.zeros((len(gloves), len(JOINTS)))
        for i, glove in enumerate(gloves):
            g = self._gloves.get(glove)
            if g is not None and glove not in self.calibrated:
                scale[i], offset[i] = g.scale, g.offset
        return scale, offset

    def replay(self, glove: str, angles: F64, positions: npt.NDArray[np.int64]) -> tuple[F64, F64]:
        """Observe a stream (n, 7) in order; the map after each of `positions` (sorted): what
        the service would have used for the window ending there."""
        scale = np.ones((len(positions), len(JOINTS)))
        offset = np.zeros((len(positions), len(JOINTS)))
        want = {int(p): i for i, p in enumerate(positions)}
        for p in range(len(angles)):
            self.observe(glove, angles[p])
            i = want.get(p)
            if i is not None:
                s, o = self.maps([glove])
                scale[i], offset[i] = s[0], o[0]
        return scale, offset

    def forget(self, glove: str) -> None:
        self._gloves.pop(glove, None)
        self.calibrated.discard(glove)

    def __len__(self) -> int:
        return len(self._gloves)


LEARNED = frozenset({"ridge", "learned"})  # the candidates fitted on the training people


def mapped(x: F64, scale: F64, offset: F64) -> F64:
    """Windows (N, w, 7) or hands (N, 7) of N gloves through their maps (N, 7)."""
    if x.ndim == 3:
        out: F64 = x * scale[:, None, :] + offset[:, None, :]
        return out
    out = x * scale + offset
    return out


def unmapped(y: F64, scale: F64, offset: F64) -> F64:
    """Hands (…, N, 7) in the reference's range → the gloves' own."""
    out: F64 = (y - offset) / scale
    return out


class ServiceNorms:
    """What the service keeps: one `GloveNormalizer` per model (each has its own reference);
    a model without a reference, or `enabled` False, is served without (maps None)."""

    def __init__(self, enabled: bool, *, max_gloves: int = 100_000) -> None:
        self.enabled = enabled
        self.max_gloves = max_gloves
        self._by_model: dict[int, GloveNormalizer | None] = {}

    def _for(self, model: Any) -> GloveNormalizer | None:
        key = id(model)
        if key not in self._by_model:
            ref = reference_of(model.provenance) if self.enabled else None
            self._by_model[key] = (
                GloveNormalizer(ref, max_gloves=self.max_gloves) if ref is not None else None
            )
        return self._by_model[key]

    def observe(self, model: Any, glove: str, angles: F64, *, calibrated: bool) -> None:
        gn = self._for(model)
        if gn is not None:
            gn.observe(glove, angles, calibrated=calibrated)

    def maps(self, model: Any, gloves: Sequence[str]) -> tuple[F64, F64] | None:
        gn = self._for(model)
        return gn.maps(gloves) if gn is not None else None
