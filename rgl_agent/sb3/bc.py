"""Behaviour-cloning warm start: ORCA demonstrations mapped to the env's action space, then
maximum-likelihood pretraining of an SB3 model's actor.

The demonstrator is the ORCA robot with a 0.15 m safety margin (the imitation-learning
demonstrator of MP-RGL). Its velocity becomes the action the SB3 policy would have to output:
the normalised command (velocity / v_pref) for ``Box(-1, 1, (2,))``, the nearest of the 81
discrete actions (Euclidean in m/s, :func:`crowdnav_env.action_table`) for ``Discrete(81)``; the
demonstrator acts with that mapped action, so the states are those the mapped actions reach.
Only episodes that end in success are kept.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

from crowdnav_env import TRAIN_SEED_RANGE

from ..policies import ORCAPolicy
from ..rollout import discounted_returns, greedy_chooser, run_episodes

__all__ = ["DEMO_SAFETY_MARGIN", "Demonstrations", "collect_demonstrations", "pretrain"]

DEMO_SAFETY_MARGIN = 0.15  # m added to every radius by the demonstrator


@dataclass(frozen=True)
class Demonstrations:
    """Transitions of the kept episodes. observations: key -> (T, *shape) float32; actions: (T,)
    int64 (discrete) or (T, 2) float32 (normalised command); returns: (T,) discounted return of
    the rewards the env (with its wrappers) gave, from each step to the episode's end."""

    observations: dict[str, np.ndarray]
    actions: np.ndarray
    returns: np.ndarray
    episodes: int
    kept: int

    def __len__(self) -> int:
        return int(self.actions.shape[0])


def collect_demonstrations(
    make_env: Callable[[], gym.Env], episodes: int, seed: int, gamma: float, safety_margin: float = DEMO_SAFETY_MARGIN
) -> Demonstrations:
    """Run the ORCA demonstrator for ``episodes`` episodes of ``make_env()`` (seeds drawn from the
    training seed range by ``np.random.default_rng(seed)``) and keep the successful ones.

    gamma: discount of ``returns``. The env's unwrapped ``config`` (a CrowdNavConfig) sets the
    demonstrator's kinematics and speeds."""
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be an integer >= 1, got {episodes!r}")
    if not 0.0 < gamma <= 1.0:
        raise ValueError(f"gamma must be in (0, 1], got {gamma!r}")
    env = make_env()
    config = env.unwrapped.config
    orca = ORCAPolicy(env.observation_space, env.action_space, config=config, safety_margin=safety_margin)
    seeds = np.random.default_rng(seed).integers(*TRAIN_SEED_RANGE, size=episodes)
    obs_rows: dict[str, list[np.ndarray]] = {k: [] for k in env.observation_space.spaces}
    act_rows: list[Any] = []
    ret_rows: list[np.ndarray] = []
    kept = 0
    for ep in run_episodes([env], seeds.tolist(), greedy_chooser(orca), keep_obs=True):
        if ep.event != "success":
            continue
        kept += 1
        for k, rows in obs_rows.items():
            rows.extend(o[k] for o in ep.obs[:-1])
        act_rows.extend(ep.actions)
        ret_rows.append(discounted_returns(ep.rewards, gamma).astype(np.float32))
    env.close()
    if kept == 0:
        raise RuntimeError(f"the ORCA demonstrator succeeded in none of {episodes} episodes; nothing to clone")
    discrete = isinstance(env.action_space, spaces.Discrete)
    return Demonstrations(
        observations={k: np.stack(v).astype(np.float32) for k, v in obs_rows.items()},
        actions=np.asarray(act_rows, dtype=np.int64 if discrete else np.float32),
        returns=np.concatenate(ret_rows),
        episodes=episodes,
        kept=kept,
    )


def pretrain(
    model: Any, demos: Demonstrations, epochs: int, batch_size: int = 256, lr: float = 1e-3, seed: int = 0
) -> list[float]:
    """Maximum-likelihood pretraining of ``model``'s actor on ``demos``; returns the mean loss per epoch.

    PPO / A2C: -log pi(a|s) of the policy's distribution, plus (same optimiser) the squared error of
    the value head against the demonstrations' discounted returns, so the critic does not start out
    random under a good actor. DQN: cross-entropy of softmax(Q(s, .)) against the demonstrated action
    (the target network is synced after). SAC: -log pi(a|s) of the squashed Gaussian (commands
    clipped to +-0.999 so that atanh stays finite). Minibatches are shuffled by a generator seeded
    with ``seed``.
    """
    from stable_baselines3 import DQN, SAC
    from stable_baselines3.common.policies import ActorCriticPolicy

    for name, v, lo in (("epochs", epochs, 1), ("batch_size", batch_size, 1)):
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            raise ValueError(f"{name} must be an integer >= {lo}, got {v!r}")
    if not lr > 0:
        raise ValueError(f"lr must be > 0, got {lr!r}")
    policy = model.policy
    device = policy.device
    obs_t = {k: torch.as_tensor(v, device=device) for k, v in demos.observations.items()}
    act_t = torch.as_tensor(demos.actions, device=device)
    ret_t = torch.as_tensor(demos.returns, device=device)
    if isinstance(model, DQN):
        params = list(model.q_net.parameters())
    elif isinstance(model, SAC):
        params = list(model.actor.parameters())
        act_t = act_t.clamp(-0.999, 0.999)
    elif isinstance(policy, ActorCriticPolicy):
        params = list(policy.parameters())
    else:
        raise TypeError(f"behaviour cloning supports PPO, A2C, SAC and DQN models, got {type(model).__name__}")
    opt = torch.optim.Adam(params, lr=lr)
    gen = torch.Generator().manual_seed(seed)
    policy.set_training_mode(True)
    losses = []
    n = len(demos)
    for _ in range(epochs):
        order = torch.randperm(n, generator=gen).to(device)
        total = 0.0
        for start in range(0, n, batch_size):
            idx = order[start : start + batch_size]
            obs = {k: v[idx] for k, v in obs_t.items()}
            act = act_t[idx]
            if isinstance(model, DQN):
                loss = torch.nn.functional.cross_entropy(model.q_net(obs), act)
            elif isinstance(model, SAC):
                mean, log_std, kw = model.actor.get_action_dist_params(obs)
                loss = -model.actor.action_dist.proba_distribution(mean, log_std, **kw).log_prob(act).mean()
            else:
                values, log_prob, _ = policy.evaluate_actions(obs, act)
                loss = -log_prob.mean() + 0.5 * torch.nn.functional.mse_loss(values.flatten(), ret_t[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(idx)
        losses.append(total / n)
    if isinstance(model, DQN):
        model.q_net_target.load_state_dict(model.q_net.state_dict())
    policy.set_training_mode(False)
    return losses
