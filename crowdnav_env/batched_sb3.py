"""Stable-Baselines3's ``VecEnv`` over the batched vector env (SB3 is imported when this module is).

:class:`SB3BatchedVecEnv` runs a :class:`~crowdnav_env.batched.BatchedCrowdEnv` in Gymnasium's
SAME_STEP autoreset mode and presents SB3's conventions: a sub-env whose episode ends is reset in the
same ``step``, its returned observation is the new episode's first, and its info is the ended step's
with ``terminal_observation`` (that step's observation) and ``TimeLimit.truncated`` (truncated and
not terminated) added, exactly what ``DummyVecEnv`` over ``gym.make(env_id)`` returns. Episode
statistics (``info["episode"]``) come from SB3's ``VecMonitor``
(:func:`crowdnav_env.vector.make_sb3_vec_env` with ``vec_env_cls="batched"`` adds it)::

    from crowdnav_env.vector import make_sb3_vec_env
    venv = make_sb3_vec_env("CrowdCircle-v0", n_envs=64, vec_env_cls="batched", seed=0)
    PPO("MultiInputPolicy", venv).learn(100_000)
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode

from .batched import BatchedCrowdEnv
from .optional import require

_vec_env = require("stable_baselines3.common.vec_env", "crowdnav_env.batched_sb3 (SB3's VecEnv of BatchedCrowdEnv)",
                   None)

__all__ = ["SB3BatchedVecEnv"]


class SB3BatchedVecEnv(_vec_env.VecEnv):
    """SB3 ``VecEnv`` of ``num_envs`` sub-envs of ``env_id`` (``gym.make(env_id, **env_kwargs)`` each),
    stepped together by :class:`~crowdnav_env.batched.BatchedCrowdEnv`.

    ``seed(s)`` then ``reset()`` seeds sub-env i with s + i (SB3's rule); later resets continue each
    sub-env's generator. ``infos[i]`` holds the single env's info keys (``is_success``, ``event``,
    ``reward_terms``, ``min_dist``, ``time``, ``step``) plus ``TimeLimit.truncated``, and
    ``terminal_observation`` when the episode ended; ``reset_infos[i]`` the last reset's info.
    Attributes and methods of sub-envs (``get_attr``, ``env_method``) are the batched env's.
    """

    def __init__(self, num_envs: int, env_id: str = "CrowdCircle-v0", **env_kwargs: Any) -> None:
        if "autoreset_mode" in env_kwargs:
            raise ValueError("SB3BatchedVecEnv sets autoreset_mode itself (SB3 resets in the same step)")
        env = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point",
                           autoreset_mode=AutoresetMode.SAME_STEP, **env_kwargs)
        if not isinstance(env.unwrapped, BatchedCrowdEnv):
            raise ValueError(f"{env_id!r} has no BatchedCrowdEnv vector entry point; register it with crowdnav_env")
        self.env: BatchedCrowdEnv = env.unwrapped
        super().__init__(self.env.num_envs, self.env.single_observation_space, self.env.single_action_space)
        self._actions: np.ndarray | None = None

    def reset(self):
        options = self._options
        if any(o != options[0] for o in options):
            raise ValueError("SB3BatchedVecEnv resets every sub-env with the same options; got different ones")
        obs, info = self.env.reset(seed=list(self._seeds), options=options[0] or None)
        self.reset_infos = [{"time": t, "step": s} for t, s in zip(info["time"].tolist(), info["step"].tolist())]
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        obs, reward, terminated, truncated, info = self.env.step(self._actions)
        done = terminated | truncated
        infos = _per_env(info, ~done, self.num_envs)
        time_limit = (truncated & ~terminated).tolist()
        if done.any():
            final = _per_env(info["final_info"], done, self.num_envs)
            for i in np.flatnonzero(done).tolist():
                infos[i] = final[i]
                infos[i]["terminal_observation"] = info["final_obs"][i]
                self.reset_infos[i] = {"time": 0.0, "step": 0}
        for i, t in enumerate(time_limit):
            infos[i]["TimeLimit.truncated"] = t
        return obs, reward.astype(np.float32), done, infos

    def close(self) -> None:
        self.env.close()

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(self.env, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        raise AttributeError(f"SB3BatchedVecEnv's sub-envs share one BatchedCrowdEnv; cannot set {attr_name!r}")

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        raise AttributeError(
            f"SB3BatchedVecEnv's sub-envs are rows of one BatchedCrowdEnv, not env objects; cannot call {method_name!r}"
        )

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]


def _per_env(info: dict[str, Any], mask: np.ndarray, n: int) -> list[dict[str, Any]]:
    """The single env's info dicts (Python values) of the sub-envs in ``mask`` from a batched info
    (the others get empty dicts)."""
    out: list[dict[str, Any]] = [{} for _ in range(n)]
    if not mask.any() or "is_success" not in info:
        return out
    terms = info["reward_terms"]
    columns = zip(
        mask.tolist(), info["is_success"].tolist(), info["event"].tolist(), terms["success"].tolist(),
        terms["collision"].tolist(), terms["discomfort"].tolist(), info["min_dist"].tolist(), info["time"].tolist(),
        info["step"].tolist(),
    )
    for i, (m, ok, event, s, c, d, dist, t, k) in enumerate(columns):
        if m:
            out[i] = {"is_success": ok, "event": event, "reward_terms": {"success": s, "collision": c, "discomfort": d},
                      "min_dist": dist, "time": t, "step": k}
    return out
