"""Vectorised single-robot envs.

Gymnasium's own vector envs need nothing from here::

    import gymnasium as gym
    import crowdnav_env  # registers the ids
    envs = gym.make_vec("CrowdCircle-v0", num_envs=8, vectorization_mode="async")  # or "sync"

Sub-env ``i`` of ``envs.reset(seed=s)`` is exactly ``gym.make("CrowdCircle-v0").reset(seed=s + i)``.

Stable-Baselines3's ``SubprocVecEnv`` starts its workers with ``forkserver`` (or ``spawn``), so a
worker has not imported ``crowdnav_env`` and does not know the plain id ``"CrowdCircle-v0"``
(``gymnasium.error.NameNotFound`` in the worker, ``ConnectionResetError`` in the parent). Use the
module-qualified id ``"crowdnav_env:CrowdCircle-v0"``, a factory from :func:`make_env_fn`, or
:func:`make_sb3_vec_env`, which does both::

    from crowdnav_env.vector import make_sb3_vec_env
    venv = make_sb3_vec_env("CrowdCircle-v0", n_envs=8, vec_env_cls="subproc", seed=0)

``vec_env_cls="batched"`` steps all sub-envs together in this process
(:class:`crowdnav_env.batched_sb3.SB3BatchedVecEnv`, bit for bit the ``"dummy"`` vec env's numbers).
"""

from __future__ import annotations

import functools
from typing import Any, Callable

import gymnasium as gym

__all__ = ["make_env_fn", "make_sb3_vec_env"]


def _make(env_id: str, kwargs: dict[str, Any], **extra: Any) -> gym.Env:
    import crowdnav_env  # noqa: F401  (registers the ids in a fresh worker process)

    return gym.make(env_id, **{**kwargs, **extra})


def make_env_fn(env_id: str = "CrowdCircle-v0", **kwargs: Any) -> Callable[..., gym.Env]:
    """A picklable zero-argument factory of ``gym.make(env_id, **kwargs)`` that works in any
    worker process (fork, forkserver or spawn)."""
    return functools.partial(_make, env_id, dict(kwargs))


def make_sb3_vec_env(
    env_id: str = "CrowdCircle-v0",
    n_envs: int = 8,
    *,
    vec_env_cls: str = "subproc",
    seed: int | None = None,
    start_method: str | None = None,
    monitor: bool = True,
    **env_kwargs: Any,
):
    """An SB3 ``SubprocVecEnv`` (``vec_env_cls="subproc"``) or ``DummyVecEnv`` (``"dummy"``) of
    ``n_envs`` copies of ``gym.make(env_id, **env_kwargs)``, each wrapped in SB3's ``Monitor``
    when ``monitor`` (so ``info["episode"]`` and ``is_success`` reach the logger); or
    (``"batched"``) one :class:`~crowdnav_env.batched_sb3.SB3BatchedVecEnv` of them, wrapped in
    SB3's ``VecMonitor`` (the same ``info["episode"]`` and ``is_success``) when ``monitor``.

    With ``seed`` s, env ``i`` is reset with seed s + i on the first ``reset()``, as in SB3's
    ``make_vec_env``. ``start_method`` is passed to ``SubprocVecEnv`` (default: SB3's choice).
    """
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    if vec_env_cls not in ("subproc", "dummy", "batched"):
        raise ValueError(f"vec_env_cls must be 'subproc', 'dummy' or 'batched', got {vec_env_cls!r}")
    if isinstance(n_envs, bool) or not isinstance(n_envs, int) or n_envs < 1:
        raise ValueError(f"n_envs must be an integer >= 1, got {n_envs!r}")
    if vec_env_cls == "batched":
        if start_method is not None:
            raise ValueError(
                f"start_method is for vec_env_cls='subproc' (no worker processes here), got {start_method!r}"
            )
        from .batched_sb3 import SB3BatchedVecEnv

        venv = SB3BatchedVecEnv(n_envs, env_id, **env_kwargs)
        if monitor:
            venv = VecMonitor(venv, info_keywords=("is_success",))
        if seed is not None:
            venv.seed(seed)
            venv.action_space.seed(seed)
        return venv
    factory = make_env_fn(env_id, **env_kwargs)
    fns = [functools.partial(_monitored, factory) if monitor else factory for _ in range(n_envs)]
    if vec_env_cls == "dummy":
        venv = DummyVecEnv(fns)
    else:
        venv = SubprocVecEnv(fns, start_method=start_method)
    if seed is not None:
        venv.seed(seed)
        venv.action_space.seed(seed)
    return venv


def _monitored(factory: Callable[[], gym.Env]) -> gym.Env:
    from stable_baselines3.common.monitor import Monitor

    return Monitor(factory(), info_keywords=("is_success",))
