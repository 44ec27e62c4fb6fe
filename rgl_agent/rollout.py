"""Episodes of a policy in several envs at once: one lock-step loop for every caller.

:func:`run_episodes` runs one episode per seed, ``len(envs)`` at a time, and asks a *chooser* for
the actions of every running env in one batched call. Evaluation (:mod:`rgl_agent.evaluation`),
training (demonstrations, exploration, validation) and the renderer all drive episodes through
it, so an episode is the same episode whoever runs it. Every finished :class:`Episode` carries
its :class:`crowdnav_env.metrics.EpisodeRecord` (the paper's metrics are computed once, by
``crowdnav_env.metrics``).

A chooser is ``choose(slots, batch) -> actions``: ``slots`` are the indices of the running envs,
``batch`` their stacked observations (the Dict keys, leading dimension ``len(slots)``); it returns
one env action per slot.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from crowdnav_env import CrowdNavConfig
from crowdnav_env.gym_env import CrowdNavEnv
from crowdnav_env.metrics import EpisodeRecord, EpisodeRecorder

__all__ = ["Episode", "Chooser", "StepObserver", "run_episodes", "greedy_chooser", "planner_chooser", "orca_chooser",
           "make_envs", "stack_observations", "discounted_returns"]

Chooser = Callable[[list[int], dict[str, np.ndarray]], list]
#: ``observe(slot, env, action, info)`` after every step of the env in ``slot`` (e.g. to draw it).
StepObserver = Callable[[int, CrowdNavEnv, Any, dict[str, Any]], None]


@dataclass
class Episode:
    """One finished episode. ``obs[t]`` is the observation before step t and ``obs[T]`` the last
    (empty unless the run kept observations); ``min_dists[t]``: ``info["min_dist"]`` of step t in
    m; ``event``: success, collision or timeout; ``terminated``: ended by an event (not the time
    limit); ``record``: its metrics."""

    seed: int | None
    obs: list[dict[str, np.ndarray]] = field(default_factory=list)
    actions: list = field(default_factory=list)
    rewards: list[float] = field(default_factory=list)
    min_dists: list[float] = field(default_factory=list)
    event: str = "none"
    terminated: bool = False
    record: EpisodeRecord | None = None

    @property
    def steps(self) -> int:
        return len(self.rewards)

    def transitions(self, gamma: float | None = None, drop_last: bool = False) -> dict[str, Any]:
        """(s, r, s', done) tensors with leading dim T; done is 1 only on a terminal last step;
        ``mc_value``: the Monte-Carlo return from s discounted by ``gamma`` per step (0 if None).
        ``drop_last``: leave out the last transition (T - 1 rows; the Monte-Carlo returns of the
        others still include its reward): the original RGL code's bug, kept for an ablation
        (``TrainConfig.store_last_transition``). Needs the episode's observations."""
        import torch

        if len(self.obs) != self.steps + 1:
            raise ValueError(f"episode {self.seed} kept {len(self.obs)} observations for {self.steps} steps; "
                             "run it with keep_obs=True to build transitions")
        t = self.steps
        keys = tuple(self.obs[0])
        arr = {k: np.stack([o[k] for o in self.obs]) for k in keys}
        done = np.zeros(t, np.float32)
        if self.terminated:
            done[-1] = 1.0
        out = {k: torch.from_numpy(arr[k][:-1]) for k in keys}
        out.update({f"next_{k}": torch.from_numpy(arr[k][1:]) for k in keys})
        out["reward"] = torch.tensor(self.rewards, dtype=torch.float32)
        out["done"] = torch.from_numpy(done)
        out["mc_value"] = (torch.from_numpy(discounted_returns(self.rewards, gamma)).float() if gamma is not None
                           else torch.zeros(t))
        return {k: v[:-1] for k, v in out.items()} if drop_last else out


def discounted_returns(rewards: Sequence[float], gamma: float) -> np.ndarray:
    """G_s = sum_{t >= s} gamma^(t - s) r_t for every step s (float64)."""
    g = np.zeros(len(rewards))
    acc = 0.0
    for i in range(len(rewards) - 1, -1, -1):
        acc = rewards[i] + gamma * acc
        g[i] = acc
    return g


def make_envs(config: CrowdNavConfig, n: int, **changes: Any) -> list[CrowdNavEnv]:
    """``n`` single-robot envs with ``config``'s settings and ``changes`` on top."""
    cfg = config.to_dict()
    cfg.pop("robot_num", None)
    cfg.update(changes)
    return [CrowdNavEnv(**cfg) for _ in range(n)]


def stack_observations(obs: Sequence[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Dict observations -> one Dict of arrays with a leading batch dimension."""
    return {k: np.stack([o[k] for o in obs]) for k in obs[0]}


def run_episodes(envs: Sequence[CrowdNavEnv], seeds: Sequence[int | None], choose: Chooser, keep_obs: bool = True,
                 observe: StepObserver | None = None, max_steps: int | None = None,
                 record_extra: dict[str, Any] | None = None,
                 reset_options: Callable[[int | None], dict[str, Any] | None] | None = None) -> list[Episode]:
    """One episode per seed, ``len(envs)`` at a time in lock step (see the module docstring).
    ``envs``: Gymnasium envs over ``CrowdNavEnv`` (wrapped or not); ``keep_obs``: keep every
    observation (training needs them; evaluation does not); ``observe``: called after every step;
    ``max_steps``: cut every episode after that many steps (its event stays "none");
    ``record_extra``: fields added to every record (e.g. the method); ``reset_options(seed)``: the
    ``options`` of each episode's reset (e.g. a given scenario). Returns the episodes in the order
    of ``seeds``."""
    if max_steps is not None and max_steps < 0:
        raise ValueError(f"max_steps must be >= 0 or None, got {max_steps}")
    out: list[Episode] = []
    for start in range(0, len(seeds), len(envs)):
        wave = [None if s is None else int(s) for s in seeds[start: start + len(envs)]]
        episodes = [Episode(s) for s in wave]
        current, recorders = [], []
        for env, ep in zip(envs, episodes):
            o, _ = env.reset(seed=ep.seed, options=None if reset_options is None else reset_options(ep.seed))
            core = env.unwrapped
            current.append(o)
            recorders.append(EpisodeRecorder(core.config, ep.seed, core.sim.robots.position[0]))
            if keep_obs:
                ep.obs.append(o)
        running = list(range(len(wave))) if max_steps != 0 else []
        while running:
            actions = choose(running, stack_observations([current[i] for i in running]))
            still = []
            for i, a in zip(running, actions):
                env, ep = envs[i], episodes[i]
                o, r, term, trunc, info = env.step(a)
                recorders[i].add(r, info, env.unwrapped.sim.robots.position[0])
                ep.actions.append(a)
                ep.rewards.append(float(r))
                ep.min_dists.append(float(info["min_dist"]))
                current[i] = o
                if keep_obs:
                    ep.obs.append(o)
                if observe is not None:
                    observe(i, env, a, info)
                if term or trunc:
                    ep.event = info["event"] if info["event"] != "none" else "timeout"
                    ep.terminated = bool(term)
                elif max_steps is None or ep.steps < max_steps:
                    still.append(i)
            running = still
        for ep, recorder in zip(episodes, recorders):
            ep.record = recorder.record(**(record_extra or {}))
        out.extend(episodes)
    return out


def greedy_chooser(policy) -> Chooser:
    """Any policy with SB3's ``predict`` (ours, an SB3 model): its deterministic actions."""

    def choose(slots, batch):
        actions, _ = policy.predict(batch, deterministic=True)
        return [int(a) if np.ndim(a) == 0 else a for a in actions]

    return choose


def orca_chooser(policy) -> Chooser:
    """ORCA as a continuous controller: each ORCA velocity as the env's normalised command
    (:meth:`ORCAPolicy.velocity_to_action` for a Box action space: velocity / v_pref for a holonomic
    robot; speed and heading change for a unicycle one), clipped to [-1, 1]."""
    if policy.discrete:
        raise ValueError("orca_chooser needs an ORCAPolicy built on a continuous (Box) action space, "
                         "got one on a Discrete space")

    def choose(slots, batch):
        acts = []
        n = len(batch["robot"])
        # the obstacle edges where the world has them (padding only: none)
        edges = batch["obstacles"].astype(np.float64) if "obstacles" in batch else [None] * n
        edge_mask = batch["obstacle_mask"] if "obstacles" in batch else [None] * n
        for r, h, m, e, em in zip(batch["robot"].astype(np.float64), batch["humans"].astype(np.float64), batch["mask"],
                                  edges, edge_mask):
            v = policy.velocity_to_action(policy.orca_velocity(r, h, m, e, em), float(r[8]))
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
