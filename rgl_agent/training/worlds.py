"""Training on a mix of worlds (``TrainConfig.worlds``): validation of the mix, the world of each
episode, and one env that plays whichever world an episode draws, with one observation shape.

A mix is a tuple of ``(weight, settings)``: ``settings`` are CrowdNavConfig fields laid over
``TrainConfig.env``, optionally with ``"env_id"`` (a registered id, e.g. ``"CrowdCorridor-v0"``,
whose settings come first). Every world keeps the robot and action setup of ``TrainConfig.env``
(:data:`ROBOT_SETUP`): the policy, its planner and its reward model are built once for all.

The world of a training episode is a weighted draw from a stream keyed by the episode's env seed,
which is itself a function of the run seed, the phase and the episode index
(:mod:`.seeding`), so any worker count, round size or resume draws the same world. Validation runs
a fixed mix: validation episode i plays world ``i % len(worlds)``.

Observation spaces differ between worlds (human count, obstacle keys). :class:`WorldMixEnv` pads
every observation to the largest human count and the largest obstacle-edge count of the mix, with
zero rows and mask 0 (the env's own padding): the networks take any number of humans, the replay
memory needs one shape, and a world without obstacles shows all-padding ``obstacles`` keys when
some world of the mix has them.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from types import MappingProxyType
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from crowdnav_env import ENV_IDS, CrowdNavConfig
from crowdnav_env.gym_env import CrowdNavEnv

from .seeding import derive_seed

__all__ = ["ROBOT_SETUP", "PHASE_WORLD", "WorldsError", "normalize_worlds", "world_configs", "world_of_episode",
           "WeightedWorlds", "FixedWorlds", "WorldMixEnv", "make_mix_envs", "validation_worlds"]

#: Settings every world of a mix shares with ``TrainConfig.env`` (the robot, its actions, rewards, clock).
ROBOT_SETUP = ("robot_num", "time_step", "time_limit", "kinematics", "action_type", "robot_radius", "robot_v_pref",
               "gamma", "success_reward", "collision_penalty", "discomfort_dist", "discomfort_penalty_factor",
               "legacy")
#: The key of the world-choice stream (after the phases of :mod:`.seeding`).
PHASE_WORLD = 7


class WorldsError(ValueError):
    """A mix of worlds is invalid; the message names the bad entry."""


def normalize_worlds(worlds: Any, env: CrowdNavConfig) -> tuple[tuple[float, Mapping[str, Any]], ...]:
    """Validate a mix and return it frozen: ``((weight, read-only settings), ...)``.

    Raises :class:`WorldsError` naming the entry: not a (weight, dict) pair, a weight that is not a
    finite number > 0, settings that are not JSON, an unknown ``env_id``, settings that are not a
    valid CrowdNavConfig, or a robot/action setting that differs from ``env``'s."""
    if isinstance(worlds, (str, bytes)) or not isinstance(worlds, Sequence):
        raise WorldsError(f"worlds must be a sequence of (weight, settings) pairs, got {worlds!r}")
    out = []
    for i, entry in enumerate(worlds):
        if isinstance(entry, (str, bytes)) or not isinstance(entry, Sequence) or len(entry) != 2:
            raise WorldsError(f"worlds[{i}] must be a (weight, settings dict) pair, got {entry!r}")
        weight, settings = entry
        if isinstance(weight, bool) or not isinstance(weight, (int, float)) or not (math.isfinite(weight)
                                                                                    and weight > 0):
            raise WorldsError(f"worlds[{i}]: the weight must be a finite number > 0, got {weight!r}")
        if not isinstance(settings, Mapping) or not all(isinstance(k, str) for k in settings):
            raise WorldsError(f"worlds[{i}]: the settings must be a dict of CrowdNavConfig fields, got {settings!r}")
        try:
            frozen = json.loads(json.dumps(dict(settings), sort_keys=True))  # a private copy; must be JSON
        except (TypeError, ValueError) as e:
            raise WorldsError(f"worlds[{i}]: the settings must be JSON values (saved in config.json): {e}") from None
        out.append((float(weight), MappingProxyType(frozen)))
        _world_config(i, frozen, env)
    return tuple(out)


def _world_config(i: int, settings: Mapping[str, Any], env: CrowdNavConfig) -> CrowdNavConfig:
    settings = dict(settings)
    env_id = settings.pop("env_id", None)
    if env_id is not None and env_id not in ENV_IDS:
        raise WorldsError(f"worlds[{i}]: env_id must be one of {sorted(ENV_IDS)}, got {env_id!r}")
    try:
        config = CrowdNavConfig.from_kwargs(**{**env.to_dict(), **ENV_IDS.get(env_id, {}), **settings})
    except (TypeError, ValueError) as e:
        raise WorldsError(f"worlds[{i}] {dict(settings)!r}: {e}") from None
    for key in ROBOT_SETUP:
        if getattr(config, key) != getattr(env, key):
            raise WorldsError(f"worlds[{i}]: {key} is {getattr(config, key)!r}, but every world must keep the "
                              f"training env's {getattr(env, key)!r} (the robot and action setup: {list(ROBOT_SETUP)})")
    return config


def world_configs(worlds: Sequence[tuple[float, Mapping[str, Any]]], env: CrowdNavConfig) -> list[CrowdNavConfig]:
    """The env settings of each world of a (validated) mix, in order."""
    return [_world_config(i, s, env) for i, (_, s) in enumerate(worlds)]


def world_of_episode(weights: Sequence[float], seed: int) -> int:
    """The world index of the training episode whose env seed is ``seed``: a draw with probability
    weight / sum(weights) from a stream keyed by the seed alone."""
    u = derive_seed(int(seed), PHASE_WORLD) / 2.0**63  # uniform in [0, 1)
    cum = np.cumsum(np.asarray(weights, dtype=np.float64))
    return int(min(np.searchsorted(cum / cum[-1], u, side="right"), len(cum) - 1))


class WeightedWorlds:
    """Seed -> world index for training episodes (:func:`world_of_episode`); picklable."""

    def __init__(self, weights: Sequence[float]) -> None:
        self.weights = tuple(float(w) for w in weights)

    def __call__(self, seed: int | None) -> int:
        if seed is None:
            raise ValueError("an episode of a mix of worlds needs a seed (its world is drawn from it)")
        return world_of_episode(self.weights, seed)


class FixedWorlds:
    """Seed -> world index from a table (validation's fixed mix); a seed not in it is refused."""

    def __init__(self, table: Mapping[int, int]) -> None:
        self.table = dict(table)

    def __call__(self, seed: int | None) -> int:
        if seed not in self.table:
            raise ValueError(f"seed {seed!r} is not one of this fixed mix's {len(self.table)} seeds")
        return self.table[seed]


def validation_worlds(seeds: Sequence[int], n_worlds: int) -> FixedWorlds:
    """Validation's fixed mix: the i-th seed plays world i % n_worlds."""
    return FixedWorlds({int(s): i % n_worlds for i, s in enumerate(seeds)})


class WorldMixEnv(gym.Env):
    """One env over several worlds (a :class:`CrowdNavEnv` each); ``reset(seed=s)`` plays world
    ``choose(s)``. Observations are padded to the largest human and obstacle-edge counts of the
    worlds (see the module docstring). ``unwrapped`` / ``config`` / ``sim`` are those of the world
    of the current episode (the episode loop reads its config and simulator); ``world``: its index."""

    metadata = {"render_modes": []}

    def __init__(self, configs: Sequence[CrowdNavConfig], choose: Callable[[int | None], int], **changes: Any) -> None:
        if not configs:
            raise ValueError("a mix needs at least one world")
        self.worlds = []
        for c in configs:
            kwargs = c.to_dict()
            kwargs.pop("robot_num", None)
            self.worlds.append(CrowdNavEnv(**{**kwargs, **changes}))
        self.choose = choose
        self.action_space = self.worlds[0].action_space
        self.observation_space = _union_space([w.observation_space for w in self.worlds])
        self.world = 0

    @property
    def unwrapped(self) -> CrowdNavEnv:  # type: ignore[override]
        return self.worlds[self.world]

    @property
    def config(self) -> CrowdNavConfig:
        return self.worlds[self.world].config

    @property
    def sim(self):
        return self.worlds[self.world].sim

    def _pad(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        out = {}
        for key, space in self.observation_space.spaces.items():
            a = np.zeros(space.shape, dtype=space.dtype)
            if key in obs:
                a[tuple(slice(0, n) for n in obs[key].shape)] = obs[key]
            out[key] = a
        return out

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        self.world = self.choose(seed)
        obs, info = self.worlds[self.world].reset(seed=seed, options=options)
        return self._pad(obs), {**info, "world": self.world}

    def step(self, action):
        obs, reward, terminated, truncated, info = self.worlds[self.world].step(action)
        return self._pad(obs), reward, terminated, truncated, {**info, "world": self.world}

    def close(self) -> None:
        for w in self.worlds:
            w.close()


def _union_space(spaces_: Sequence[spaces.Dict]) -> spaces.Dict:
    """The Dict space holding every world's observations: each key at its largest row count, with
    the widest bounds of the worlds that have it."""
    keys: dict[str, list[spaces.Box]] = {}
    for s in spaces_:
        for k, box in s.spaces.items():
            keys.setdefault(k, []).append(box)
    out = {}
    for k, boxes in keys.items():
        shape = tuple(max(b.shape[d] for b in boxes) for d in range(len(boxes[0].shape)))
        lo = min(float(np.min(b.low)) for b in boxes)
        hi = max(float(np.max(b.high)) for b in boxes)
        if k in ("mask", "obstacle_mask"):
            lo = min(lo, 0.0)  # padding rows
        out[k] = spaces.Box(lo, hi, shape, boxes[0].dtype)
    return spaces.Dict(out)


def make_mix_envs(worlds: Sequence[tuple[float, Mapping[str, Any]]], env: CrowdNavConfig, n: int,
                  choose: Callable[[int | None], int] | None = None, **changes: Any) -> list[WorldMixEnv]:
    """``n`` mix envs over a validated mix; ``choose`` defaults to the weighted training draw."""
    configs = world_configs(worlds, env)
    choose = WeightedWorlds([w for w, _ in worlds]) if choose is None else choose
    return [WorldMixEnv(configs, choose, **changes) for _ in range(n)]


def training_envs(config, n: int, action_type: str, choose: Callable[[int | None], int] | None = None) -> list:
    """``n`` envs of a :class:`~rgl_agent.training.config.TrainConfig`: its ``env`` alone (no mix),
    or mix envs over its ``worlds`` (``choose``: the seed -> world rule, default the weighted draw)."""
    from ..rollout import make_envs

    if not config.worlds:
        return make_envs(config.env, n, action_type=action_type)
    return make_mix_envs(config.worlds, config.env, n, choose, action_type=action_type)
