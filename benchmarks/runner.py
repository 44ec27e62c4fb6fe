"""Evaluation runner: policies on seeded episodes, batched across episodes, in worker processes.

A :class:`MethodSpec` names a policy (a method and where its weights come from). :func:`evaluate`
runs it on a list of seeds and returns one record per episode. Episodes run in lockstep chunks of
``CHUNK`` seeds (one batched ``predict`` per step for the whole chunk); chunks are spread over
worker processes. The chunking does not depend on the number of workers, so any worker count
gives exactly the records of a single process.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np

from crowdnav_env.gym_env import CrowdNavEnv
from crowdnav_env.metrics import EpisodeRecorder

__all__ = ["MethodSpec", "evaluate", "evaluate_many", "build_policy", "CHUNK"]

CHUNK = 25  # episodes stepped in lockstep by one batched policy call


@dataclass(frozen=True)
class MethodSpec:
    """One row source of a table.

    method: a name of ``rgl_agent.POLICY_NAMES``. label: the row label (defaults to the method).
    checkpoint: a policy file path, or None for the shipped pretrained checkpoint of
    ``train_seed`` (ORCA needs none). train_seed: the training seed of a pretrained checkpoint.
    policy_kwargs: settings applied to the policy (``safety_margin`` for ORCA; ``depth`` and
    ``width`` for the planning policies). env_overrides: env settings this method needs (ORCA
    runs with continuous actions: it is a velocity controller). factory: instead of a method,
    any ``env -> policy`` callable (a module-level function, so that workers can import it)
    whose policy has SB3's ``predict``.
    """

    method: str
    label: str = ""
    checkpoint: str | None = None
    train_seed: int | None = None
    policy_kwargs: dict[str, Any] = field(default_factory=dict)
    env_overrides: dict[str, Any] = field(default_factory=dict)
    factory: Callable[[CrowdNavEnv], Any] | None = None

    @property
    def row(self) -> str:
        return self.label or self.method


def build_policy(spec: MethodSpec, env: CrowdNavEnv):
    """The policy of ``spec`` for ``env``'s spaces and settings. Raises FileNotFoundError for a
    missing checkpoint and ValueError for an unknown method."""
    if spec.factory is not None:
        return spec.factory(env)
    import rgl_agent

    if spec.method not in rgl_agent.POLICY_NAMES:
        raise ValueError(f"unknown method {spec.method!r}; valid methods are {list(rgl_agent.POLICY_NAMES)}")
    kwargs = dict(spec.policy_kwargs)
    planning = {k: kwargs.pop(k) for k in ("depth", "width") if k in kwargs}
    if spec.method == "orca":
        policy = rgl_agent.make_policy("orca", env.observation_space, env.action_space, config=env.config, **kwargs)
    elif spec.checkpoint is not None:
        if not Path(spec.checkpoint).exists():
            raise FileNotFoundError(f"checkpoint {spec.checkpoint!r} of {spec.row} does not exist")
        policy = rgl_agent.load_policy(spec.checkpoint)
    else:
        policy = rgl_agent.load_pretrained(spec.method, seed=spec.train_seed)
    if planning:
        policy.set_planning(**planning)
    policy.set_training_mode(False)
    return policy


def _run_chunk(spec: MethodSpec, env_kwargs: dict[str, Any], seeds: list[int]) -> list[dict[str, Any]]:
    """Episodes of ``seeds`` in lockstep: one batched predict per step for every live episode."""
    import torch

    torch.set_num_threads(1)
    kwargs = {**env_kwargs, **spec.env_overrides}
    envs = [CrowdNavEnv(**kwargs) for _ in seeds]
    policy = build_policy(spec, envs[0])
    obs, recorders = [], []
    for env, seed in zip(envs, seeds):
        o, _ = env.reset(seed=seed)
        obs.append(o)
        recorders.append(EpisodeRecorder(env.config, seed, o["robot"][:2]))
    live = list(range(len(seeds)))
    records: list[dict[str, Any] | None] = [None] * len(seeds)
    decision_time, decisions = 0.0, 0
    while live:
        batch = {k: np.stack([obs[i][k] for i in live]) for k in obs[live[0]]}
        t0 = time.perf_counter()
        actions, _ = policy.predict(batch, deterministic=True)
        decision_time += time.perf_counter() - t0
        decisions += len(live)
        still = []
        for j, i in enumerate(live):
            a = actions[j]
            a = int(a) if np.ndim(a) == 0 else a
            o, r, term, trunc, info = envs[i].step(a)
            obs[i] = o
            recorders[i].add(r, info, envs[i].sim.robots.position[0])
            if term or trunc:
                records[i] = recorders[i].record(method=spec.row, train_seed=spec.train_seed).to_dict()
            else:
                still.append(i)
        live = still
    for rec in records:
        rec["decision_ms_batched"] = 1e3 * decision_time / max(decisions, 1)
    return records


def _chunks(seeds: list[int]) -> list[list[int]]:
    return [seeds[i : i + CHUNK] for i in range(0, len(seeds), CHUNK)]


def evaluate_many(
    specs: Iterable[MethodSpec],
    env_kwargs: dict[str, Any],
    seeds: list[int],
    workers: int | None = None,
    progress: Callable[[int], None] | None = None,
) -> list[dict[str, Any]]:
    """Records of every spec on every seed, in (spec, seed) order. ``workers`` processes (default:
    all cores; 1 runs in this process). ``progress(n)`` is called as n more episodes finish."""
    specs = list(specs)
    tasks = [(spec, env_kwargs, chunk) for spec in specs for chunk in _chunks(list(seeds))]
    for spec in specs:  # fail fast, in this process, on a bad method or missing checkpoint
        build_policy(spec, CrowdNavEnv(**{**env_kwargs, **spec.env_overrides}))
    if workers is None:
        workers = os.cpu_count() or 1
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    results: list[list[dict[str, Any]] | None] = [None] * len(tasks)
    if workers == 1:
        for k, task in enumerate(tasks):
            results[k] = _run_chunk(*task)
            if progress:
                progress(len(task[2]))
    else:
        with cf.ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("forkserver")) as pool:
            futures = {pool.submit(_run_chunk, *task): k for k, task in enumerate(tasks)}
            for fut in cf.as_completed(futures):
                k = futures[fut]
                results[k] = fut.result()
                if progress:
                    progress(len(tasks[k][2]))
    return [rec for chunk in results for rec in chunk]


def evaluate(spec: MethodSpec, env_kwargs: dict[str, Any], seeds: list[int], workers: int | None = None) -> list[dict[str, Any]]:
    """Records of one spec on ``seeds`` (see :func:`evaluate_many`)."""
    return evaluate_many([spec], env_kwargs, seeds, workers)
