"""DDPG training with Stable-Baselines3 (the only module that imports it).

The paper's settings (section 3.4): actor and critic MLPs 256–128, replay buffer 10^5, batch
128, learning rate 10^-3, Gaussian action noise σ = 0.1, 50,000 steps. The paper does not give
the discount factor; its form here keeps SB3's default γ = 0.99. The improved form uses γ = 0
(the next window does not depend on the prediction, so the problem is a contextual bandit and
any γ > 0 only adds noise to the critic's target), predicts a correction to the ridge
predictor whose last actor layer starts at zero (so training starts from the ridge's answer),
and takes the horizon as input.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import torch
from stable_baselines3 import DDPG
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.noise import NormalActionNoise

from services.predictor.baselines import Linear, ridge_features
from services.predictor.data import Windows
from services.predictor.env import HandMotionEnv
from services.predictor.model import NET_ARCH, Kind, PredictorModel, ResidualParts, mlp
from services.predictor.progress import Progress
from shared.handmath import MinMaxNormalizer
from shared.logs import event

log = logging.getLogger("greentwin.predictor.policy")
F64 = npt.NDArray[np.float64]


@dataclass(frozen=True)
class DDPGConfig:
    steps: int = 50_000
    buffer_size: int = 100_000
    batch_size: int = 128
    learning_rate: float = 1e-3
    noise_sigma: float = 0.1
    gamma: float | None = None  # None: 0.99 for the paper's form, 0 for the improved one
    learning_starts: int = 100
    seed: int = 0
    # improved form only: the critic learns alone for this share of the steps, then the actor
    # follows at its own (smaller) learning rate; the paper's form keeps SB3's plain DDPG
    actor_warmup: float = 0.2
    actor_lr: float = 1e-4
    # improved form only: epochs of supervised pre-training of the actor on the correction
    # (y − ridge)/scale before DDPG (0: start from a zero last layer, i.e. from the ridge)
    pretrain_epochs: int = 6
    pretrain_windows: int = 60_000  # per horizon
    # improved form only: epochs of critic pre-training on actions around the pre-trained
    # actor (σ = 0.3) with their rewards, known in hindsight because the truth is known
    critic_pretrain_epochs: int = 3
    # improved form only: keep the actor that scored best on validation people (False keeps
    # the actor after the last DDPG step: the ablation uses it to show what the steps do)
    keep_best: bool = True


class _WarmDDPG(DDPG):
    """DDPG whose actor waits until the critic has seen enough rewards."""

    actor_warmup_steps = 0
    actor_lr = 1e-3

    def _update_learning_rate(self, optimizers: Any) -> None:
        super()._update_learning_rate(optimizers)
        lr = 0.0 if self.num_timesteps < self.actor_warmup_steps else self.actor_lr
        for group in self.actor.optimizer.param_groups:
            group["lr"] = lr


def make_agent(env: HandMotionEnv, cfg: DDPGConfig, gamma: float, *, warm: bool = False) -> DDPG:
    """The Stable-Baselines3 DDPG agent the training runs (tests and benchmarks build it too)."""
    cls = _WarmDDPG if warm else DDPG
    agent = cls(
        "MlpPolicy",
        env,
        learning_rate=cfg.learning_rate,
        buffer_size=cfg.buffer_size,
        batch_size=cfg.batch_size,
        gamma=gamma,
        learning_starts=cfg.learning_starts,
        action_noise=NormalActionNoise(np.zeros(7), cfg.noise_sigma * np.ones(7)),
        policy_kwargs={"net_arch": list(NET_ARCH)},
        seed=cfg.seed,
        device="cpu",
        verbose=0,
    )
    if isinstance(agent, _WarmDDPG):
        agent.actor_warmup_steps = int(cfg.actor_warmup * cfg.steps)
        agent.actor_lr = cfg.actor_lr
    return agent


class _Tick(BaseCallback):
    """Moves a progress bar every `every` steps."""

    def __init__(self, bar: Progress | None, every: int) -> None:
        super().__init__()
        self.bar = bar
        self.every = max(1, every)

    def _on_step(self) -> bool:
        if self.bar is not None and self.num_timesteps % self.every == 0:
            self.bar.update(self.every)
        return True


class _KeepBest(BaseCallback):
    """Scores the actor on validation people every `every` steps; keeps the best weights.

    The first score is the starting actor (the ridge's answer, its last layer being zero), so
    the kept actor is never worse than the ridge on the validation people.
    """

    def __init__(
        self, agent: DDPG, model: PredictorModel, val: Mapping[int, Windows], every: int
    ) -> None:
        super().__init__()
        self.agent = agent
        self.pm = model
        self.every = max(1, every)
        rng = np.random.default_rng(0)
        self.val = {}
        for k, w in val.items():
            idx = rng.choice(len(w), size=min(len(w), 4000), replace=False)
            self.val[k] = (w.x[idx], w.y[idx].astype(np.float64))
        self.best = np.inf
        self.best_state: dict[str, torch.Tensor] | None = None
        self.best_step = 0
        self.history: list[tuple[int, float]] = []

    def score(self) -> float:
        actor = self.agent.actor.mu
        errs = []
        with torch.no_grad():
            for k, (x, y) in self.val.items():
                obs = torch.as_tensor(self.pm.obs(x, k), dtype=torch.float32)
                a = actor(obs).numpy().astype(np.float64)
                errs.append(float(np.mean((self.pm.action_to_pred(x, k, a) - y) ** 2)))
        return float(np.mean(errs))

    def _check(self) -> None:
        s = self.score()
        self.history.append((self.num_timesteps, s))
        if s < self.best:
            self.best, self.best_step = s, self.num_timesteps
            self.best_state = {
                k: v.detach().clone() for k, v in self.agent.actor.mu.state_dict().items()
            }

    def _on_training_start(self) -> None:
        if self.val:
            self._check()

    def _on_step(self) -> bool:
        if self.val and self.num_timesteps % self.every == 0:
            self._check()
        return True

    def restore(self) -> None:
        if self.best_state is not None:
            self.agent.actor.mu.load_state_dict(self.best_state)


def _pretrain_actor(
    agent: DDPG,
    model: PredictorModel,
    train: Mapping[int, Windows],
    val: Mapping[int, Windows],
    cfg: DDPGConfig,
) -> list[float]:
    """Regress the actor onto the correction the ridge needed (behaviour cloning of the best
    action, which the reward makes known); keep the epoch best on validation people."""
    rng = np.random.default_rng(cfg.seed)

    def pairs(wins: Mapping[int, Windows], cap: int) -> tuple[torch.Tensor, torch.Tensor]:
        obs, target = [], []
        for k, w in wins.items():
            if not len(w):
                continue
            idx = rng.permutation(len(w))[:cap]
            x, y = w.x[idx], w.y[idx].astype(np.float64)
            zero = np.zeros((len(idx), 7))
            assert model.residual is not None
            base = model.action_to_pred(x, k, zero)
            obs.append(model.obs(x, k))
            target.append(np.clip((y - base) / model.scale_for(k), -0.99, 0.99))
        if not obs:
            return torch.zeros((0, 1)), torch.zeros((0, 7))
        return (
            torch.as_tensor(np.concatenate(obs), dtype=torch.float32),
            torch.as_tensor(np.concatenate(target), dtype=torch.float32),
        )

    ot, at = pairs(train, cfg.pretrain_windows)
    ov, av = pairs(val, 10_000)
    net = agent.actor.mu
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    best, best_state, scores = np.inf, None, []
    for _ in range(cfg.pretrain_epochs):
        perm = torch.randperm(len(ot))
        for b in range(0, len(ot), 256):
            j = perm[b : b + 256]
            loss = ((net(ot[j]) - at[j]) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        if len(ov):
            with torch.no_grad():
                score = float(((net(ov) - av) ** 2).mean())
            scores.append(score)
            if score < best:
                best = score
                best_state = {k: v.detach().clone() for k, v in net.state_dict().items()}
    if best_state is not None:
        net.load_state_dict(best_state)
    agent.actor_target.mu.load_state_dict(net.state_dict())
    return scores


def _pretrain_critic(
    agent: DDPG,
    model: PredictorModel,
    train: Mapping[int, Windows],
    cfg: DDPGConfig,
) -> list[float]:
    """Fit the critic to −Σ wᵢ(θ̂ᵢ − θᵢ)² for actions spread around the actor's (the reward is
    a known function of the action once the truth is stored), so the first actor updates
    follow a critic that already knows the reward's shape."""
    rng = np.random.default_rng(cfg.seed + 1)
    assert model.residual is not None
    obs_l, err_l = [], []
    for k, w in train.items():
        idx = rng.permutation(len(w))[: cfg.pretrain_windows]
        x, y = w.x[idx], w.y[idx].astype(np.float64)
        base = model.action_to_pred(x, k, np.zeros((len(idx), 7)))
        obs_l.append(model.obs(x, k))
        err_l.append((base - y) / model.scale_for(k))
    obs = torch.as_tensor(np.concatenate(obs_l), dtype=torch.float32)
    err0 = torch.as_tensor(np.concatenate(err_l), dtype=torch.float32)
    w7 = torch.full((7,), 1.0 / 7.0)  # in action units the weights are 1/7 (see weights_for)
    losses = []
    for _ in range(cfg.critic_pretrain_epochs):
        perm = torch.randperm(len(obs))
        total = 0.0
        for b in range(0, len(obs), 256):
            j = perm[b : b + 256]
            with torch.no_grad():
                a = (agent.actor(obs[j]) + 0.3 * torch.randn(len(j), 7)).clamp(-1, 1)
                r = -(w7 * (err0[j] + a) ** 2).sum(dim=1, keepdim=True)
            q = agent.critic(obs[j], a)[0]
            loss = ((q - r) ** 2).mean()
            agent.critic.optimizer.zero_grad()
            loss.backward()
            agent.critic.optimizer.step()
            total += float(loss.detach()) * len(j)
        losses.append(total / len(obs))
    agent.critic_target.load_state_dict(agent.critic.state_dict())
    return losses


def _zero_last_layer(model: DDPG) -> None:
    with torch.no_grad():
        for net in (model.actor.mu, model.actor_target.mu):
            last = net[-2]
            assert isinstance(last, torch.nn.Linear)
            last.weight.zero_()
            last.bias.zero_()


def extract_networks(model: DDPG) -> tuple[torch.nn.Sequential, torch.nn.Sequential]:
    """Plain torch copies of a trained agent's actor and critic (what a model file keeps)."""
    actor_sd = {k: v.detach().clone() for k, v in model.actor.mu.state_dict().items()}
    critic_sd = {k: v.detach().clone() for k, v in model.critic.q_networks[0].state_dict().items()}
    sizes_a = [int(actor_sd["0.weight"].shape[1])] + [
        int(actor_sd[f"{i}.weight"].shape[0]) for i in (0, 2, 4)
    ]
    sizes_c = [int(critic_sd["0.weight"].shape[1])] + [
        int(critic_sd[f"{i}.weight"].shape[0]) for i in (0, 2, 4)
    ]
    actor, critic = mlp(sizes_a, tanh_out=True), mlp(sizes_c, tanh_out=False)
    actor.load_state_dict(actor_sd)
    critic.load_state_dict(critic_sd)
    actor.eval()
    critic.eval()
    return actor, critic


def residual_parts(
    train: Mapping[int, Windows], val: Mapping[int, Windows], seed: int = 0
) -> tuple[ResidualParts, dict[int, float]]:
    """Fit the ridge base and the feature standardization of the improved form."""
    lin = Linear()
    lin.fit(train, val)
    rng = np.random.default_rng(seed)
    raws, resid = [], []
    for k, win in train.items():
        idx = rng.choice(len(win), size=min(len(win), 20000), replace=False)
        f = ridge_features(win.x[idx])
        raws.append(np.concatenate([f[:, :-1], f @ lin.coef[k]], axis=1))
        resid.append(win.y[idx] - lin.predict(win.x[idx], k))
    raw = np.concatenate(raws)
    std = raw.std(axis=0)
    kmax = max(train)
    rms = np.sqrt(np.mean(resid[sorted(train).index(kmax)] ** 2, axis=0))
    scale_k = {
        k: np.maximum(3.0 * np.sqrt(np.mean(r**2, axis=0)), 1e-4)
        for k, r in zip(train, resid, strict=True)
    }
    parts = ResidualParts(
        coef=dict(lin.coef),
        feat_mean=raw.mean(axis=0),
        feat_std=np.where(std > 1e-9, std, 1.0),
        scale=np.maximum(3.0 * rms, 1e-4),
        scale_k=scale_k,
    )
    return parts, lin.alpha


def train_ddpg(
    kind: Kind,
    train: Mapping[int, Windows],
    val: Mapping[int, Windows],
    norm: MinMaxNormalizer,
    bounds: tuple[F64, F64],
    cfg: DDPGConfig,
    *,
    provenance: dict[str, Any] | None = None,
    progress: Callable[[str], None] | None = None,
) -> PredictorModel:
    """Train the paper's DDPG (one model per horizon) or the improved one (one for all)."""
    torch.manual_seed(cfg.seed)
    horizons = tuple(sorted(train))
    prov: dict[str, Any] = dict(provenance or {})
    prov.update({"steps": cfg.steps, "seed": cfg.seed})
    if kind == "ddpg_paper":
        weights = tuple([1.0 / 7] * 7)
        gamma = 0.99 if cfg.gamma is None else cfg.gamma
        model = PredictorModel(kind, norm, 20, horizons, weights, bounds, {}, name=kind)
        for k in horizons:
            t0 = time.perf_counter()
            env = HandMotionEnv(train, model, [k])
            agent = make_agent(env, cfg, gamma)
            bar = Progress(cfg.steps, f"ddpg_paper {20 * k} ms") if progress else None
            agent.learn(total_timesteps=cfg.steps, callback=_Tick(bar, cfg.steps // 100))
            model.actors[k], model.critics[k] = extract_networks(agent)
            _report(progress, kind, k, cfg.steps, time.perf_counter() - t0)
        prov["gamma"] = gamma
        model.provenance = prov
        return model
    parts, alphas = residual_parts(train, val, cfg.seed)
    # joint weights: each joint's correction counts on the same scale (the reward is O(1))
    weights = tuple(float(w) for w in 1.0 / (7.0 * parts.scale**2))
    gamma = 0.0 if cfg.gamma is None else cfg.gamma
    model = PredictorModel(kind, norm, 20, horizons, weights, bounds, {}, residual=parts, name=kind)
    t0 = time.perf_counter()
    env = HandMotionEnv(train, model, horizons)
    agent = make_agent(env, cfg, gamma, warm=True)
    _zero_last_layer(agent)
    if cfg.pretrain_epochs:
        prov["pretrain_validation"] = [
            round(v, 6) for v in _pretrain_actor(agent, model, train, val, cfg)
        ]
    if cfg.critic_pretrain_epochs:
        losses = _pretrain_critic(agent, model, train, cfg)
        prov["critic_pretrain_loss"] = [round(v, 6) for v in losses]
    keep = _KeepBest(agent, model, val, cfg.steps // 20)
    bar = Progress(cfg.steps, "ddpg") if progress else None
    agent.learn(total_timesteps=cfg.steps, callback=[keep, _Tick(bar, cfg.steps // 100)])
    if cfg.keep_best:
        keep.restore()
    prov["validation_mse"] = [[int(t), round(v, 8)] for t, v in keep.history]
    prov["kept_step"] = keep.best_step if cfg.keep_best else cfg.steps
    prov["pretrained"] = bool(cfg.pretrain_epochs)
    model.actors[0], model.critics[0] = extract_networks(agent)
    _report(progress, kind, 0, cfg.steps, time.perf_counter() - t0)
    prov.update({"gamma": gamma, "ridge_alpha": {str(k): a for k, a in alphas.items()}})
    model.provenance = prov
    return model


def _report(
    progress: Callable[[str], None] | None, kind: str, k: int, steps: int, s: float
) -> None:
    event(log, logging.INFO, "ddpg_trained", kind=kind, horizon=k, steps=steps, seconds=round(s, 1))
    if progress:
        progress(f"{kind} horizon={20 * k if k else 'all'} ms: {steps} steps in {s:.1f} s")


def check_env_all(env: HandMotionEnv) -> None:
    """Gymnasium's and SB3's environment checkers (used by the tests)."""
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    gym_check(env, skip_render_check=True)
    sb3_check(env, warn=True)


def horizons_list(train: Mapping[int, Windows]) -> Sequence[int]:
    return sorted(train)
