"""Running episodes in several envs at once (the policy batched across them) and the metrics of
the paper's Table 1 (REFERENCE section 5)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
import torch
from crowdnav_env import CrowdNavConfig
from crowdnav_env.gym_env import CrowdNavEnv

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

    def transitions(self, gamma: float | None = None) -> dict[str, torch.Tensor]:
        """(s, r, s', done) tensors with leading dim T; done is 1 only on a terminal last step;
        ``mc_value``: the Monte-Carlo return from s discounted by ``gamma`` per step (0 if None)."""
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
        return out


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
def upper_bound_return(config: CrowdNavConfig) -> float:
    steps = round(2 * config.circle_radius / config.robot_v_pref / config.time_step)
    g = config.gamma_step
    return float(sum(g**j for j in range(steps)) / steps)


UPPER_BOUND_RETURN = upper_bound_return(CrowdNavConfig())


def summarize(episodes: Sequence[Episode], config: CrowdNavConfig) -> dict[str, float]:
    """Table 1 metrics (plus timeout, discomfort, path length, return from t=0) of episodes."""
    n = len(episodes)
    gamma, dt = config.gamma_step, config.time_step
    succ = [e for e in episodes if e.event == "success"]
    coll = [e for e in episodes if e.event == "collision"]
    min_time = 2 * config.circle_radius / config.robot_v_pref
    avg_ret = [float(np.mean(discounted_returns(e.rewards, gamma))) for e in episodes if e.steps]
    ret0 = [float(discounted_returns(e.rewards, gamma)[0]) for e in episodes if e.steps]
    total_time = sum(e.steps for e in episodes) * dt
    disc = [d for e in episodes for d in e.min_dists if 0.0 <= d < config.discomfort_dist]
    paths = []
    for e in succ:
        if e.obs:
            p = np.stack([o["robot"][:2] for o in e.obs]).astype(np.float64)
            paths.append(float(np.sum(np.hypot(*np.diff(p, axis=0).T))))
    nan = float("nan")
    avg = float(np.mean(avg_ret)) if avg_ret else nan
    return {
        "episodes": n,
        "success": len(succ) / n if n else nan,
        "collision": len(coll) / n if n else nan,
        "timeout": (n - len(succ) - len(coll)) / n if n else nan,
        "extra_time": float(np.mean([e.steps * dt for e in succ]) - min_time) if succ else nan,
        "nav_time": float(np.mean([e.steps * dt for e in succ])) if succ else nan,
        "avg_return": avg,
        "max_diff": upper_bound_return(config) - avg,
        "return_t0": float(np.mean(ret0)) if ret0 else nan,
        "discomfort_per_s": len(disc) / total_time if total_time else nan,
        "discomfort_mean_dmin": float(np.mean(disc)) if disc else nan,
        "path_length": float(np.mean(paths)) if paths else nan,
    }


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
