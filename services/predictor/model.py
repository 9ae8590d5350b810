"""The learned predictor as the service runs it: the actor network called directly.

A model file (torch.save of plain tensors and JSON-like values, loaded with
`weights_only=True`) holds everything inference needs: the kind, the normalization, the
window, the horizons it supports, the joint weights of its reward, the data it saw, the actor
(and critic, for online adaptation), and for the residual kind the ridge base and the
feature standardization.

Kinds:
- `ddpg_paper`: section 4.4 as written: observation = the flattened normalized window, one
  model per horizon, action a = tanh(z) mapped by the scaled tanh onto the physical limits.
- `ddpg`: the improved form: a correction to the ridge predictor, horizon given as input
  (one model for every horizon), bounded, then clipped to the physical limits.
- `direct`: a supervised network (plain MSE, no reinforcement learning; trained by
  `services/predictor/direct.py`) from the standardized window features (the window relative
  to its newest sample, that sample, the first differences, the ridge's change at every
  horizon) to a correction of the ridge's prediction at **every horizon at once**: one call
  gives the whole trajectory, clipped to the physical limits. It keeps the ridge base
  (`residual.coef`), so the service still offers the ridge as a candidate; in its
  `ResidualParts`, `feat_mean`/`feat_std` standardize the network's input and `scale_k` is
  the output scale per horizon (the ridge's residual spread per joint).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
import torch
from torch import nn

from services.predictor.baselines import ridge_features
from shared.handmath import MinMaxNormalizer

F64 = npt.NDArray[np.float64]
Kind = Literal["ddpg_paper", "ddpg", "direct"]
FORMAT = 1
NET_ARCH = (256, 128)


def mlp(sizes: Sequence[int], *, tanh_out: bool) -> nn.Sequential:
    """Linear/ReLU stack with SB3's layout (Sequential indices 0, 2, 4 …)."""
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    if tanh_out:
        layers.append(nn.Tanh())
    return nn.Sequential(*layers)


def tanh_to_bounds(a: npt.ArrayLike, lo: npt.ArrayLike, hi: npt.ArrayLike) -> F64:
    """The scaled tanh of section 4.4 given a = tanh(z) (the actor's last layer is the tanh):
    θ̂ = θmin + (θmax − θmin)/2 · (1 + a). Equal to shared.handmath.scaled_tanh(z, lo, hi)."""
    lo_a, hi_a = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    out: F64 = lo_a + (hi_a - lo_a) / 2.0 * (1.0 + np.asarray(a, np.float64))
    return out


def one_hot_horizon(k: int, n: int, horizons: Sequence[int]) -> F64:
    out = np.zeros((n, len(horizons)))
    out[:, list(horizons).index(k)] = 1.0
    return out


@dataclass
class ResidualParts:
    """What the improved form adds around the actor."""

    coef: dict[int, F64]  # ridge coefficients per horizon (features → change)
    feat_mean: F64
    feat_std: F64
    scale: F64  # per joint: the largest correction at the longest horizon, normalized units
    scale_k: dict[int, F64] = field(default_factory=dict)  # per horizon, when fitted so


def residual_obs(x: npt.ArrayLike, k: int, horizons: Sequence[int], parts: ResidualParts) -> F64:
    """Observation of the improved form: window features, the ridge's change, the horizon."""
    f = ridge_features(x)
    base_delta = f @ parts.coef[k]
    raw = np.concatenate([f[:, :-1], base_delta], axis=1)
    std: F64 = (raw - parts.feat_mean) / parts.feat_std
    return np.concatenate([std, one_hot_horizon(k, len(f), horizons)], axis=1)


def residual_base(x: npt.ArrayLike, k: int, parts: ResidualParts) -> F64:
    z = np.asarray(x, np.float64)
    out: F64 = z[:, -1, :] + ridge_features(z) @ parts.coef[k]
    return out


def residual_base_steps(x: npt.ArrayLike, ks: Sequence[int], parts: ResidualParts) -> F64:
    """`residual_base` at several horizons from one set of features: (K, N, 7)."""
    z = np.asarray(x, np.float64)
    coef = np.stack([parts.coef[k] for k in ks])  # (K, F, 7)
    out: F64 = z[None, :, -1, :] + ridge_features(z)[None] @ coef  # BLAS, not einsum
    return out


def direct_features(
    x: npt.ArrayLike,
    parts: ResidualParts,
    horizons: Sequence[int],
    *,
    diffs: bool = True,
    absolute: str = "all",
) -> tuple[F64, F64]:
    """The `direct` kind's standardized input (N, D) and the ridge's change at every horizon
    (K, N, 7), from one set of ridge features."""
    z = np.asarray(x, np.float64)
    f = ridge_features(z)  # (N, F): window − newest, newest, bias
    coef = np.concatenate([parts.coef[k] for k in horizons], axis=1)  # (F, K·7)
    delta = f @ coef  # (N, K·7)
    n_rel = (z.shape[1] - 1) * z.shape[2]
    cols = [f[:, :n_rel]]  # the window relative to its newest sample
    if absolute == "all":  # the newest sample itself
        cols.append(z[:, -1, :])
    elif absolute == "palm":  # only the palm's (physical IMU angles, not per-person ranges)
        cols.append(z[:, -1, 5:])
    if diffs:
        cols.append(np.diff(z, axis=1).reshape(len(z), -1))
    cols.append(delta)
    std: F64 = (np.concatenate(cols, axis=1) - parts.feat_mean) / parts.feat_std
    out: F64 = delta.reshape(len(z), len(horizons), -1).transpose(1, 0, 2)
    return std, out


@dataclass
class PredictorModel:
    kind: Kind
    normalizer: MinMaxNormalizer
    window: int
    horizons: tuple[int, ...]  # in samples of 20 ms
    joint_weights: tuple[float, ...]
    bounds: tuple[F64, F64]  # normalized physical limits
    actors: dict[int, nn.Sequential]  # per horizon (ddpg_paper) or {0: shared} (ddpg)
    critics: dict[int, nn.Sequential] = field(default_factory=dict)
    residual: ResidualParts | None = None
    provenance: dict[str, Any] = field(default_factory=dict)
    name: str = "ddpg"
    # the `direct` kind's input and base choices (`diffs`: first differences as features;
    # `absolute`: which newest angles are inputs, "all", "palm" or "none"; `base`: "ridge"
    # or "hold", what the correction is added to)
    options: dict[str, Any] = field(default_factory=dict)

    def actor_for(self, k: int) -> nn.Sequential:
        return self.actors[0] if self.kind == "ddpg" else self.actors[k]

    def obs(self, x: npt.ArrayLike, k: int) -> F64:
        if self.kind == "ddpg":
            assert self.residual is not None
            return residual_obs(x, k, self.horizons, self.residual)
        z = np.asarray(x, np.float64)
        return z.reshape(len(z), -1)

    def action_to_pred(self, x: npt.ArrayLike, k: int, a: npt.ArrayLike) -> F64:
        lo, hi = self.bounds
        if self.kind == "ddpg":
            assert self.residual is not None
            pred = residual_base(x, k, self.residual) + self.scale_for(k) * np.asarray(a)
            out: F64 = np.clip(pred, lo, hi)
            return out
        return tanh_to_bounds(a, lo, hi)

    def scale_for(self, k: int) -> F64:
        """The correction bound of the improved form at horizon k (per joint)."""
        assert self.residual is not None
        return self.residual.scale_k.get(k, self.residual.scale)

    def weights_for(self, k: int) -> F64:
        """Reward weights at horizon k: 1/(7·scale²) for the improved form (each joint's
        correction on the same scale), the file's joint weights otherwise."""
        if self.kind == "ddpg" and self.residual is not None and self.residual.scale_k:
            out: F64 = 1.0 / (7.0 * self.scale_for(k) ** 2)
            return out
        return np.asarray(self.joint_weights, np.float64)

    def nearest_horizon(self, k: int) -> int:
        """Clamp a wanted horizon (samples) to the ones this model supports."""
        return min(self.horizons, key=lambda h: (abs(h - k), h))

    @torch.no_grad()
    def predict(self, x: npt.ArrayLike, k: int) -> F64:
        """Batched: normalized windows (N, w, 7) → normalized hands at k samples (N, 7)."""
        if self.kind == "direct":
            out_k: F64 = self.predict_steps(x, [k])[0]
            return out_k
        obs = torch.as_tensor(self.obs(x, k), dtype=torch.float32)
        a: F64 = self.actor_for(k)(obs).numpy().astype(np.float64)
        out: F64 = self.action_to_pred(x, k, a)
        return out

    @torch.no_grad()
    def predict_steps(self, x: npt.ArrayLike, ks: Sequence[int]) -> F64:
        """`predict` at several horizons (K, N, 7); the improved form in one actor call
        (the horizon is an input), features computed once."""
        z = np.asarray(x, np.float64)
        if self.kind == "direct":
            return self._direct_steps(z, ks)
        if self.kind != "ddpg" or self.residual is None:
            return np.stack([self.predict(z, k) for k in ks])
        parts = self.residual
        f = ridge_features(z)
        n = len(z)
        coef = np.stack([parts.coef[k] for k in ks])  # (K, F, 7)
        delta = f[None] @ coef  # (K, N, 7): the ridge's change
        raw = np.concatenate(
            [np.broadcast_to(f[None, :, :-1], (len(ks), n, f.shape[1] - 1)), delta], axis=2
        )
        std = (raw - parts.feat_mean) / parts.feat_std
        hot = np.zeros((len(ks), n, len(self.horizons)))
        for i, k in enumerate(ks):
            hot[i, :, list(self.horizons).index(k)] = 1.0
        obs = np.concatenate([std, hot], axis=2).reshape(len(ks) * n, -1)
        a = self.actors[0](torch.as_tensor(obs, dtype=torch.float32)).numpy().astype(np.float64)
        scale = np.stack([self.scale_for(k) for k in ks])[:, None, :]  # (K, 1, 7)
        pred = z[None, :, -1, :] + delta + scale * a.reshape(len(ks), n, -1)
        lo, hi = self.bounds
        out: F64 = np.clip(pred, lo, hi)
        return out

    def _direct_steps(self, z: F64, ks: Sequence[int]) -> F64:
        """The `direct` kind: one network call gives every horizon; `ks` picks from them."""
        assert self.residual is not None
        parts = self.residual
        feats, delta = direct_features(
            z,
            parts,
            self.horizons,
            diffs=bool(self.options.get("diffs", True)),
            absolute=str(self.options.get("absolute", "all")),
        )
        obs = torch.as_tensor(feats, dtype=torch.float32)
        a = self.actors[0](obs).numpy().astype(np.float64)
        for i in range(1, len(self.actors)):  # an ensemble: the outputs averaged
            a += self.actors[i](obs).numpy()
        a = (a / len(self.actors)).reshape(len(z), len(self.horizons), -1).transpose(1, 0, 2)
        rows = [self.horizons.index(k) for k in ks]
        scale = np.stack([parts.scale_k[k] for k in ks])[:, None, :]  # (K, 1, 7)
        base = z[None, :, -1, :]
        if self.options.get("base", "ridge") == "ridge":
            base = base + delta[rows]
        lo, hi = self.bounds
        out: F64 = np.clip(base + scale * a[rows], lo, hi)
        return out

    # -- files ------------------------------------------------------------------------
    def save(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        blob: dict[str, Any] = {
            "format": FORMAT,
            "kind": self.kind,
            "name": self.name,
            "normalization": self.normalizer.to_dict(),
            "window": self.window,
            "horizons_ms": [20 * k for k in self.horizons],
            "joint_weights": list(self.joint_weights),
            "bounds": [self.bounds[0].tolist(), self.bounds[1].tolist()],
            "arch": list(NET_ARCH),
            "actors": {str(k): a.state_dict() for k, a in self.actors.items()},
            "critics": {str(k): c.state_dict() for k, c in self.critics.items()},
            "provenance": self.provenance,
            "options": self.options,
        }
        if self.residual is not None:
            r = self.residual
            blob["residual"] = {
                "coef": {str(k): torch.as_tensor(c) for k, c in r.coef.items()},
                "feat_mean": torch.as_tensor(r.feat_mean),
                "feat_std": torch.as_tensor(r.feat_std),
                "scale": torch.as_tensor(r.scale),
                "scale_k": {str(k): torch.as_tensor(v) for k, v in r.scale_k.items()},
            }
        torch.save(blob, path)

    @classmethod
    def load(cls, path: Path) -> PredictorModel:
        blob = torch.load(path, weights_only=True, map_location="cpu")
        if blob.get("format") != FORMAT:
            raise ValueError(f"{path}: unknown model format {blob.get('format')!r}")
        norm = MinMaxNormalizer.from_dict(blob["normalization"])
        horizons = tuple(int(h) // 20 for h in blob["horizons_ms"])
        residual = None
        if "residual" in blob:
            r = blob["residual"]
            residual = ResidualParts(
                coef={int(k): v.numpy().astype(np.float64) for k, v in r["coef"].items()},
                feat_mean=r["feat_mean"].numpy().astype(np.float64),
                feat_std=r["feat_std"].numpy().astype(np.float64),
                scale=r["scale"].numpy().astype(np.float64),
                scale_k={
                    int(k): v.numpy().astype(np.float64) for k, v in r.get("scale_k", {}).items()
                },
            )
        tanh = blob["kind"] != "direct"  # the direct kind's output is linear
        actors = {int(k): _net_from_state(sd, tanh_out=tanh) for k, sd in blob["actors"].items()}
        critics = {int(k): _net_from_state(sd, tanh_out=False) for k, sd in blob["critics"].items()}
        lo, hi = blob["bounds"]
        return cls(
            kind=blob["kind"],
            normalizer=norm,
            window=int(blob["window"]),
            horizons=horizons,
            joint_weights=tuple(float(w) for w in blob["joint_weights"]),
            bounds=(np.asarray(lo, np.float64), np.asarray(hi, np.float64)),
            actors=actors,
            critics=critics,
            residual=residual,
            provenance=dict(blob["provenance"]),
            name=str(blob.get("name", blob["kind"])),
            options=dict(blob.get("options", {})),
        )


def _net_from_state(sd: Mapping[str, torch.Tensor], *, tanh_out: bool) -> nn.Sequential:
    weights = [sd[k] for k in sorted(sd, key=_layer_order) if k.endswith(".weight")]
    sizes = [int(weights[0].shape[1])] + [int(w.shape[0]) for w in weights]
    net = mlp(sizes, tanh_out=tanh_out)
    net.load_state_dict(dict(sd))
    net.eval()
    return net


def _layer_order(key: str) -> int:
    return int(key.split(".")[0])
