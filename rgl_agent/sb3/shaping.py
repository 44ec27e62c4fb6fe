"""Potential-based progress shaping as a Gymnasium wrapper (the env's own reward stays the default).

With Phi(s) = -scale * |goal - position| (m), each step adds F = gamma * Phi(s') - Phi(s), where
Phi(s') = 0 when s' is terminal (success or collision). Over any episode the discounted shaping
sums to gamma^T Phi(s_T) - Phi(s_0) (Phi(s_T) = 0 if it terminated), a quantity fixed by the start
state for terminated episodes, so with ``gamma`` equal to the learner's discount the optimal policy
is unchanged (Ng, Harada and Russell, 1999). A truncated (time-limit) step keeps the real potential
of s': the episode did not end in the MDP, the learner bootstraps from s'.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

__all__ = ["ProgressRewardVecWrapper", "ProgressRewardWrapper", "potential"]


def potential(observation: dict[str, np.ndarray], scale: float) -> float:
    """Phi = -scale * distance from the robot (robot[0:2]) to its goal (robot[5:7]), in reward units."""
    robot = np.asarray(observation["robot"], dtype=np.float64)
    return -scale * math.hypot(robot[5] - robot[0], robot[6] - robot[1])


def _check(scale: Any, gamma: Any, observation_space: gym.Space) -> None:
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not (math.isfinite(scale) and scale > 0):
        raise ValueError(f"scale must be a finite number > 0 (reward per metre), got {scale!r}")
    if isinstance(gamma, bool) or not isinstance(gamma, (int, float)) or not 0.0 < gamma <= 1.0:
        raise ValueError(f"gamma must be a number in (0, 1], got {gamma!r}")
    if not isinstance(observation_space, gym.spaces.Dict) or "robot" not in observation_space.spaces:
        raise ValueError(f"env must have a Dict observation with a 'robot' key, got {observation_space}")


class ProgressRewardWrapper(gym.Wrapper):
    """Adds F = gamma * Phi(s') - Phi(s) to the reward, as ``info["reward_terms"]["progress"]``.

    env: a crowd-navigation env with the Dict observation (robot px, py at 0:2, goal at 5:7).
    scale: reward per metre of progress, > 0. gamma: the learner's per-step discount, in (0, 1]
    (``env.unwrapped.gamma_step``, 0.974004 in the benchmark, is what ``rgl_agent.sb3.train`` uses).
    ``is_success``, ``event`` and the env's other terms pass through unchanged.
    """

    def __init__(self, env: gym.Env, scale: float, gamma: float) -> None:
        super().__init__(env)
        _check(scale, gamma, env.observation_space)
        self.scale, self.gamma = float(scale), float(gamma)
        self._phi: float | None = None

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        self._phi = potential(obs, self.scale)
        return obs, info

    def step(self, action: Any):
        if self._phi is None:
            raise RuntimeError("call reset() before step()")
        obs, reward, terminated, truncated, info = self.env.step(action)
        phi_next = 0.0 if terminated else potential(obs, self.scale)
        progress = self.gamma * phi_next - self._phi
        self._phi = phi_next
        info = dict(info)
        info["reward_terms"] = {**info.get("reward_terms", {}), "progress": progress}
        return obs, float(reward) + progress, terminated, truncated, info


def _vec_env_wrapper_base():
    from crowdnav_env.optional import require

    return require("stable_baselines3.common.vec_env", "ProgressRewardVecWrapper", None).VecEnvWrapper


class ProgressRewardVecWrapper(_vec_env_wrapper_base()):
    """:class:`ProgressRewardWrapper` on an SB3 ``VecEnv`` whose sub-envs cannot be wrapped one by one
    (``crowdnav_env.batched_sb3.SB3BatchedVecEnv``): the same F per sub-env and step, added to the
    rewards; at an episode's end s' is SB3's ``info["terminal_observation"]`` (Phi = 0 if it terminated,
    i.e. ended without ``TimeLimit.truncated``). Put it outside a ``VecMonitor`` so that the logged episode
    returns stay the env's own reward. ``info["reward_terms"]["progress"]`` is set as the per-env wrapper sets it.
    """

    def __init__(self, venv, scale: float, gamma: float) -> None:
        super().__init__(venv)
        _check(scale, gamma, venv.observation_space)
        self.scale, self.gamma = float(scale), float(gamma)
        self._phi: np.ndarray | None = None

    def _potentials(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return np.array([potential({"robot": r}, self.scale) for r in obs["robot"]], dtype=np.float64)

    def reset(self):
        obs = self.venv.reset()
        self._phi = self._potentials(obs)
        return obs

    def step_wait(self):
        if self._phi is None:
            raise RuntimeError("call reset() before step()")
        obs, rewards, dones, infos = self.venv.step_wait()
        phi_obs = self._potentials(obs)  # the next episode's first state where an episode ended
        progress = np.empty(len(rewards), dtype=np.float64)
        for i, info in enumerate(infos):
            if dones[i]:
                terminated = not info.get("TimeLimit.truncated", False)
                phi_next = 0.0 if terminated else potential(info["terminal_observation"], self.scale)
            else:
                phi_next = phi_obs[i]
            progress[i] = self.gamma * phi_next - self._phi[i]
            info["reward_terms"] = {**info.get("reward_terms", {}), "progress": float(progress[i])}
        self._phi = phi_obs
        return obs, (rewards.astype(np.float64) + progress).astype(rewards.dtype), dones, infos
