"""The same-instant measure (issue 16): what each consumer showed or commanded, against the
recorded hand at that same instant (pure: arrays and parsed rows in, numbers out).

The replay knows the true hand at every instant: the probe records each real sample's
`t_sense_ns` on its own clock (the "true" trajectory rows), and `Truth.at` interpolates
between them. Each consumer says what it showed (or commanded) and for which instant, already
on the probe's clock (the probe corrects the stamps of other hosts with its offset estimates;
`services/latency_probe/consumers.py` reads the messages). Two errors per consumer:

- **shown**: what it showed or commanded − the true hand at that instant;
- **raw**: what showing the newest real sample would have given at that instant − the truth.

Both in the normalized MSE of `greentwin predictor evaluate` (`ErrorSum`, its one
implementation; min–max of the model's normalization, per joint, then the mean over joints),
plus the RMSE in degrees. Palm angles are compared as the smallest angle between them.

For the arm commander the "hand" is the arm's joints: the commander's own hand → joints mapping
(`services/arm_commander/mapping.py`) of the true hand at the instant the arm is expected to
reach the command (`t_reach_ns`), against the joints it aimed at (`aim`, before limits) and
those mapped from the newest real sample (`aim_raw`); also against the joints it actually sent
(after smoothing and limits). Joint errors are normalized by each joint's range in the arm's
config (max_deg − min_deg), over the joints the mapping drives (a constant joint has no error).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from services.arm_commander.config import ArmConfig
from services.arm_commander.mapping import hand_to_joints
from services.predictor.evaluate import ErrorSum
from shared.handmath import MinMaxNormalizer
from shared.schemas import ARM_JOINTS, JOINTS, HandAngles

F64 = npt.NDArray[np.float64]
Mask = npt.NDArray[np.bool_]
TILT = [JOINTS.index("palm_x"), JOINTS.index("palm_y")]
# The truth is not interpolated across a hole longer than this (samples lost on the way to
# the probe): an instant inside one is left out rather than guessed.
MAX_GAP_MS = 100.0


def wrap180(x: npt.ArrayLike) -> F64:
    """Angles in [−180, 180)."""
    out: F64 = (np.asarray(x, dtype=np.float64) + 180.0) % 360.0 - 180.0
    return out


@dataclass(frozen=True)
class Truth:
    """The recorded hand: sample instants (ms, probe clock) and the seven angles (degrees)."""

    t_ms: F64
    v: F64
    take_starts_ms: F64 = field(default_factory=lambda: np.zeros(0))
    max_gap_ms: float = MAX_GAP_MS

    @classmethod
    def build(
        cls,
        t_ms: npt.ArrayLike,
        values: npt.ArrayLike,
        take_starts_ms: npt.ArrayLike = (),
        max_gap_ms: float = MAX_GAP_MS,
    ) -> Truth:
        t = np.asarray(t_ms, dtype=np.float64).reshape(-1)
        v = np.asarray(values, dtype=np.float64).reshape(len(t), len(JOINTS))
        order = np.argsort(t, kind="stable")
        t, v = t[order], v[order]
        keep = np.concatenate([[True], np.diff(t) > 0]) if len(t) else np.zeros(0, bool)
        starts = np.sort(np.asarray(take_starts_ms, dtype=np.float64).reshape(-1))
        return cls(t[keep], v[keep], starts, max_gap_ms)

    def at(self, t_ms: npt.ArrayLike) -> tuple[F64, Mask]:
        """The hand at each instant (linear between samples; palm angles unwrapped first) and
        whether it is known there (inside the recording, not across a hole)."""
        t = np.asarray(t_ms, dtype=np.float64).reshape(-1)
        out = np.full((len(t), len(JOINTS)), np.nan)
        if len(self.t_ms) < 2 or not len(t):
            return out, np.zeros(len(t), dtype=bool)
        v = self.v.copy()
        v[:, TILT] = np.unwrap(v[:, TILT], period=360.0, axis=0)
        i1 = np.clip(np.searchsorted(self.t_ms, t), 1, len(self.t_ms) - 1)
        i0 = i1 - 1
        gap = self.t_ms[i1] - self.t_ms[i0]
        ok = (t >= self.t_ms[0]) & (t <= self.t_ms[-1]) & (gap <= self.max_gap_ms)
        w = np.clip((t - self.t_ms[i0]) / gap, 0.0, 1.0)
        out = v[i0] + w[:, None] * (v[i1] - v[i0])
        out[:, TILT] = wrap180(out[:, TILT])
        out[~ok] = np.nan
        return out, ok

    def after_take_start(self, t_ms: npt.ArrayLike, window_ms: float) -> Mask:
        """Whether each instant lies between the last sample before a take's start (the truth
        there is a jump from one take to the next) and `window_ms` after that start."""
        t = np.asarray(t_ms, dtype=np.float64).reshape(-1)
        starts = self.take_starts_ms
        if not len(starts):
            return np.zeros(len(t), dtype=bool)
        before = np.searchsorted(self.t_ms, starts) - 1
        lo = np.where(before >= 0, self.t_ms[np.clip(before, 0, None)], starts)
        lo = np.minimum(lo, starts)
        k = np.searchsorted(lo, t, side="left") - 1
        out: Mask = (k >= 0) & (t < starts[np.clip(k, 0, None)] + window_ms)
        return out


def _errors(truth: F64, shown: F64, norm: MinMaxNormalizer, wrap: Sequence[int]) -> ErrorSum:
    d = shown - truth
    if wrap:
        d[:, list(wrap)] = wrap180(d[:, list(wrap)])
    acc = ErrorSum(names=norm.names)
    acc.add(norm.transform(truth + d), norm.transform(truth), norm)
    return acc


def _brief(acc: ErrorSum) -> dict[str, Any]:
    s = acc.summary()
    mse, rmse = dict(s["mse"]), dict(s["rmse_deg"])
    return {
        "mse": mse.pop("overall"),
        "rmse_deg": rmse.pop("overall"),
        "mse_by_joint": mse,
        "rmse_deg_by_joint": rmse,
    }


def _ratio(a: float, b: float) -> float | None:
    return a / b if b > 0 else None


def _compare(
    truth: F64,
    candidates: Mapping[str, F64],
    keep: Mask,
    norm: MinMaxNormalizer,
    wrap: Sequence[int],
) -> dict[str, Any]:
    out: dict[str, Any] = {"n": int(keep.sum())}
    for name, values in candidates.items():
        out[name] = _brief(_errors(truth[keep], values[keep], norm, wrap)) if keep.any() else None
    raw, shown = out.get("raw"), out.get("shown")
    out["shown_vs_raw"] = (
        _ratio(shown["mse"], raw["mse"]) if raw is not None and shown is not None else None
    )
    return out


def score_hand(
    consumer: str,
    t_ms: npt.ArrayLike,
    shown: npt.ArrayLike,
    raw: npt.ArrayLike,
    truth: Truth,
    norm: MinMaxNormalizer,
    *,
    take_window_ms: float | None = None,
) -> dict[str, Any]:
    """One hand consumer (twin_state, the page): shown and raw against the truth at t_ms.

    Only instants where the truth, the shown hand and the raw sample are all known count, so
    shown and raw are scored on the same instants. With `take_window_ms` the result also has
    `within_takes`: the same without the instants that soon after the start of a take (the
    replay jumps from one take to the next, which no consumer can foresee)."""
    t = np.asarray(t_ms, dtype=np.float64).reshape(-1)
    s = np.asarray(shown, dtype=np.float64).reshape(len(t), len(JOINTS))
    r = np.asarray(raw, dtype=np.float64).reshape(len(t), len(JOINTS))
    true, known = truth.at(t)
    keep = known & np.isfinite(s).all(axis=1) & np.isfinite(r).all(axis=1)
    out: dict[str, Any] = {
        "consumer": consumer,
        **_compare(true, {"raw": r, "shown": s}, keep, norm, TILT),
    }
    if take_window_ms is not None:
        inside = keep & ~truth.after_take_start(t, take_window_ms)
        out["within_takes"] = {
            "left_out_ms_after_take_start": take_window_ms,
            **_compare(true, {"raw": r, "shown": s}, inside, norm, TILT),
        }
    return out


# -- the arm ------------------------------------------------------------------------------


def driven_joints(config: ArmConfig) -> tuple[str, ...]:
    """The joints the mapping moves (a constant joint is never wrong)."""
    return tuple(j for j in ARM_JOINTS if config.mapping[j].source != "constant")


def arm_normalizer(config: ArmConfig, names: Sequence[str]) -> MinMaxNormalizer:
    """Each joint's range in the arm's config (min_deg … max_deg)."""
    return MinMaxNormalizer(
        tuple(names),
        tuple(config.joints[j].min_deg for j in names),
        tuple(config.joints[j].max_deg for j in names),
    )


def _hand(h: npt.ArrayLike) -> HandAngles:
    a = np.asarray(h, dtype=np.float64)
    return HandAngles.from_array(np.concatenate([np.clip(a[:5], 0.0, 45.0), wrap180(a[5:])]))


def mapped(hands: F64, config: ArmConfig) -> F64:
    """The commander's hand → joints mapping of each row (NaN rows stay NaN)."""
    out = np.full((len(hands), len(ARM_JOINTS)), np.nan)
    for i, h in enumerate(hands):
        if np.isfinite(h).all():
            out[i] = hand_to_joints(_hand(h), config)
    return out


def reach_latency_ms(config: ArmConfig) -> float:
    """How long after a command the arm is expected to be there when the command does not say:
    the slowest servo's command latency (the servo-model driver has no serial line)."""
    return 1e3 * max(config.servo(j).latency_s for j in ARM_JOINTS)


@dataclass
class ArmRows:
    """The arm commands of one run (probe clock), as the scorer takes them."""

    t_reach_ms: F64
    aim: F64  # (N, 6)
    aim_raw: F64
    commanded: F64
    source: str  # "fields" (the commander said) or "derived" (from the sample it acted on)


def arm_rows(
    rows: Sequence[Mapping[str, str]],
    true_by_seq: Mapping[int, Sequence[float]],
    config: ArmConfig,
) -> ArmRows:
    """The `arm_commands.csv` rows that followed the glove, with what they aimed at.

    With the commander's `t_reach_ns`, `aim` and `aim_raw`, those. Without them (a commander
    that predicts nothing), the command aimed at the mapping of the sample it acted on (the one
    whose glove_ingest hop it carries, carried forward to the commands after it) — which is
    also the newest real sample, so aim and aim_raw are the same — and the arm is expected to
    get there `reach_latency_ms` after the command."""
    t, aim, raw, cmd = [], [], [], []
    fields = 0
    last_hand: Sequence[float] | None = None
    for r in rows:
        seq = r.get("input_seq") or ""
        if seq and int(seq) in true_by_seq:
            last_hand = true_by_seq[int(seq)]
        if r.get("source") != "glove":
            continue
        joints = [float(r[f"j_{j}"]) for j in ARM_JOINTS]
        has = all(r.get(f"aim_{j}") not in (None, "") for j in ARM_JOINTS)
        if has:
            fields += 1
            a = [float(r[f"aim_{j}"]) for j in ARM_JOINTS]
            ar_ok = all(r.get(f"raw_{j}") not in (None, "") for j in ARM_JOINTS)
            ar = [float(r[f"raw_{j}"]) for j in ARM_JOINTS] if ar_ok else [np.nan] * 6
        elif last_hand is not None:
            a = list(hand_to_joints(_hand(last_hand), config))
            ar = a
        else:
            continue
        reach = r.get("t_reach_ns") or ""
        t.append(int(reach) / 1e6 if reach else int(r["t_ns"]) / 1e6 + reach_latency_ms(config))
        aim.append(a)
        raw.append(ar)
        cmd.append(joints)

    def arr(x: list[Any]) -> F64:
        return np.asarray(x, dtype=np.float64).reshape(-1, len(ARM_JOINTS))

    return ArmRows(
        np.asarray(t, dtype=np.float64),
        arr(aim),
        arr(raw),
        arr(cmd),
        "fields" if t and fields == len(t) else "derived" if not fields else "mixed",
    )


def score_arm(
    rows: ArmRows, truth: Truth, config: ArmConfig, *, take_window_ms: float | None = None
) -> dict[str, Any]:
    """The arm commander: aim (shown), aim_raw (raw) and the joints sent (commanded) against
    the mapping of the true hand at the instant the arm is expected to reach each command."""
    names = driven_joints(config)
    cols = [ARM_JOINTS.index(j) for j in names]
    norm = arm_normalizer(config, names)
    hands, known = truth.at(rows.t_reach_ms)
    target = mapped(hands, config)[:, cols]
    cands = {"raw": rows.aim_raw[:, cols], "shown": rows.aim[:, cols]}
    cands["commanded"] = rows.commanded[:, cols]
    keep = known & np.isfinite(cands["raw"]).all(axis=1) & np.isfinite(cands["shown"]).all(axis=1)
    out: dict[str, Any] = {
        "consumer": "arm_commander",
        "aim_from": rows.source,
        "joints": list(names),
        **_compare(target, cands, keep, norm, ()),
    }
    if take_window_ms is not None:
        inside = keep & ~truth.after_take_start(rows.t_reach_ms, take_window_ms)
        out["within_takes"] = {
            "left_out_ms_after_take_start": take_window_ms,
            **_compare(target, cands, inside, norm, ()),
        }
    return out


def not_reported(consumer: str, why: str) -> dict[str, Any]:
    """A consumer that said nothing: no numbers, and why."""
    return {"consumer": consumer, "n": 0, "raw": None, "shown": None, "not_reported": why}
