"""Running episodes in several envs at once (the policy batched across them) and the metrics of
the paper's Table 1 (REFERENCE section 5)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
import torch
from crowdnav_env import CrowdNavConfig, metrics
from crowdnav_env.gym_env import CrowdNavEnv
from crowdnav_env.metrics import return_upper_bound

__all__ = ["Episode", "run_episodes", "summarize", "make_envs", "stack_observations", "orca_chooser",
           "planner_chooser", "evaluate", "UPPER_BOUND_RETURN"]

KEYS = ("robot", "humans", "mask")


@dataclass
class Episode:
    """One finished episode. ``obs[t]`` is the observation before step t; ``obs[T]`` the last."""

    seed: int
    obs: list[dict[str, np.ndarray]] = field(default_factory=list)
    actions: list = field(default_factory=list)
    rewards: list[float] = field(default_factory=list)
    min_dists: list[float] = field(default_factory=list)
    event: str = "none"
    terminated: bool = False

    @property
    def steps(self) -> int:
        return len(self.rewards)

    def transitions(self, gamma: float | None = None, drop_last: bool = False) -> dict[str, torch.Tensor]:
        """(s, r, s', done) tensors with leading dim T; done is 1 only on a terminal last step;
        ``mc_value``: the Monte-Carlo return from s discounted by ``gamma`` per step (0 if None).
        ``drop_last``: leave out the last transition (T - 1 rows; the Monte-Carlo returns of the
        others still include its reward): RGL's bug, kept for ablations
        (``TrainConfig.store_last_transition``)."""
        t = self.steps
        arr = {k: np.stack([o[k] for o in self.obs]) for k in KEYS}
        done = np.zeros(t, np.float32)
        if self.terminated:
            done[-1] = 1.0
        out = {k: torch.from_numpy(arr[k][:-1]) for k in KEYS}
        out.update({f"next_{k}": torch.from_numpy(arr[k][1:]) for k in KEYS})
        out["reward"] = torch.tensor(self.rewards, dtype=torch.float32)
        out["done"] = torch.from_numpy(done)
        out["mc_value"] = torch.from_numpy(discounted_returns(self.rewards, gamma)).float() if gamma is not None else torch.zeros(t)
        return {k: v[:-1] for k, v in out.items()} if drop_last else out


def discounted_returns(rewards: Sequence[float], gamma: float) -> np.ndarray:
    """G_s = sum_{t >= s} gamma^(t - s) r_t for every step s (float64)."""
    g = np.zeros(len(rewards))
    acc = 0.0
    for i in range(len(rewards) - 1, -1, -1):
        acc = rewards[i] + gamma * acc
        g[i] = acc
    return g


def make_envs(config: CrowdNavConfig, n: int, **changes) -> list[CrowdNavEnv]:
    cfg = config.to_dict()
    cfg.pop("robot_num", None)
    cfg.update(changes)
    return [CrowdNavEnv(**cfg) for _ in range(n)]


def stack_observations(obs: Sequence[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    return {k: np.stack([o[k] for o in obs]) for k in KEYS}


Chooser = Callable[[list[int], dict[str, np.ndarray]], list]


def run_episodes(envs: Sequence[CrowdNavEnv], seeds: Sequence[int], choose: Chooser, keep_obs: bool = True) -> list[Episode]:
    """Run one episode per seed, ``len(envs)`` at a time in lock step; ``choose(slots, batch)``
    gets the env slots still running and their stacked observations and returns one env action
    per slot. Returns the episodes in the order of ``seeds``."""
    out: list[Episode] = []
    for start in range(0, len(seeds), len(envs)):
        wave = list(seeds[start : start + len(envs)])
        eps = [Episode(int(s)) for s in wave]
        cur = []
        for env, ep in zip(envs, eps):
            o, _ = env.reset(seed=ep.seed)
            cur.append(o)
            if keep_obs:
                ep.obs.append(o)
        running = list(range(len(wave)))
        while running:
            actions = choose(running, stack_observations([cur[i] for i in running]))
            still = []
            for i, a in zip(running, actions):
                o, r, term, trunc, info = envs[i].step(a)
                ep = eps[i]
                ep.actions.append(a)
                ep.rewards.append(float(r))
                ep.min_dists.append(float(info["min_dist"]))
                cur[i] = o
                if keep_obs:
                    ep.obs.append(o)
                if term or trunc:
                    ep.event = info["event"] if info["event"] != "none" else "timeout"
                    ep.terminated = bool(term)
                else:
                    still.append(i)
            running = still
        out.extend(eps)
    return out


def orca_chooser(policy, v_pref: float) -> Chooser:
    """ORCA as a continuous controller: its velocity / v_pref as the normalised command."""

    def choose(slots, batch):
        acts = []
        for r, h, m in zip(batch["robot"].astype(np.float64), batch["humans"].astype(np.float64), batch["mask"]):
            v = policy.orca_velocity(r, h, m) / v_pref
            acts.append(np.clip(v, -1.0, 1.0).astype(np.float32))
        return acts

    return choose


def planner_chooser(policy, epsilon: float | Sequence[float] = 0.0, rng: np.random.Generator | None = None,
                    n_actions: int = 81) -> Chooser:
    """The planner's action (batched over the running envs); with probability ``epsilon`` per
    decision (one number, or one per env slot) a uniformly random action from ``rng``."""
    eps = np.asarray(epsilon, dtype=np.float64)

    def choose(slots, batch):
        idx = policy.plan(batch).action.numpy()
        if np.any(eps > 0.0):
            e = eps if eps.ndim == 0 else eps[np.asarray(slots)]
            explore = rng.random(len(idx)) < e
            random = rng.integers(0, n_actions, len(idx))
            idx = np.where(explore, random, idx)
        return [int(a) for a in idx]

    return choose


#: Avg. Return of the straight-line robot reaching the goal at 8 s: (1/32) sum_j gamma^j.
UPPER_BOUND_RETURN = return_upper_bound(CrowdNavConfig())


def summarize(episodes: Sequence[Episode], config: CrowdNavConfig) -> dict[str, float]:
    """Table 1 metrics (plus timeout, discomfort, path length, return from t=0) of episodes,
    computed by the benchmark's own :func:`crowdnav_env.metrics.summarize`."""
    gamma, dt = config.gamma_step, config.time_step
    records = []
    for e in episodes:
        returns = discounted_returns(e.rewards, gamma)
        disc = [d for d in e.min_dists if 0.0 <= d < config.discomfort_dist]
        path = 0.0
        if len(e.obs) > 1:
            p = np.stack([o["robot"][:2] for o in e.obs]).astype(np.float64)
            path = float(np.sum(np.hypot(*np.diff(p, axis=0).T)))
        records.append({
            "event": e.event, "steps": e.steps, "nav_time": e.steps * dt,
            "avg_return": float(np.mean(returns)) if e.steps else 0.0,
            "discounted_return": float(returns[0]) if e.steps else 0.0,
            "discomfort_steps": len(disc), "discomfort_min_dist_sum": float(sum(disc)), "path_length": path,
        })
    if not records:
        keys = [k for k in metrics.SUMMARY_KEYS if k != "episodes"] + ["return_t0", "discomfort_mean_dmin"]
        return {"episodes": 0, **{k: float("nan") for k in keys if k not in ("discounted_return", "discomfort_min_dist")}}
    s = metrics.summarize(records, config)
    s["return_t0"] = s.pop("discounted_return")
    s["discomfort_mean_dmin"] = s.pop("discomfort_min_dist")
    return s


def evaluate(policy, seeds: Sequence[int], config: CrowdNavConfig | None = None, num_envs: int = 100,
             keep_obs: bool = True, envs: Sequence[CrowdNavEnv] | None = None) -> tuple[dict[str, float], list[Episode]]:
    """Greedy episodes of ``policy`` on ``seeds`` (``num_envs`` at a time, or on the given
    ``envs``); ORCA runs as a continuous controller. Returns (summary, episodes)."""
    from ..policies import ORCAPolicy

    config = policy.config if config is None else config
    n = max(1, min(num_envs, len(seeds)))
    orca = isinstance(policy, ORCAPolicy)
    if envs is None:
        envs = make_envs(config, n, action_type="continuous" if orca else "discrete")
    with torch.no_grad():
        if orca:
            eps = run_episodes(envs, seeds, orca_chooser(policy, config.robot_v_pref), keep_obs)
        else:
            eps = run_episodes(envs, seeds, planner_chooser(policy), keep_obs)
    return summarize(eps, config), eps
