"""The one evaluation function: a policy over a list of seeds, batched, across workers.

:func:`evaluate` runs greedy episodes of one policy and returns an :class:`Evaluation`: one record
per episode (``crowdnav_env.metrics.EpisodeRecord`` as a dict, in seed order) and their aggregate
(``crowdnav_env.metrics.summarize``). :func:`evaluate_specs` does the same for several policies
sharing one pool of workers. The benchmark table, training validation, the render CLI and the
result scripts all call these.

Episodes run in lock-step chunks of ``CHUNK`` seeds (one batched ``predict`` per step for the whole
chunk, :func:`rgl_agent.rollout.run_episodes`); chunks are spread over worker processes (or Ray
tasks). The chunking does not depend on the number of workers or the backend, so every worker count
and backend gives exactly the records of a single process.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
import time
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

from crowdnav_env import CrowdNavConfig, benchmark_seeds
from crowdnav_env.gym_env import CrowdNavEnv
from crowdnav_env.legacy import LEGACY_SPLITS, legacy_case
from crowdnav_env.metrics import summarize

from ..rollout import greedy_chooser, run_episodes
from .resolve import PolicySpec

__all__ = ["Evaluation", "evaluate", "evaluate_specs", "check_specs", "env_settings_for", "case_seeds", "CHUNK",
           "BACKENDS", "CASES"]

CHUNK = 25  # episodes stepped in lock step by one batched policy call
BACKENDS = ("local", "ray")
#: ``seeds``: each episode from ``reset(seed=s)`` (the benchmark's splits); ``legacy``: the original
#: code's own cases (``crowdnav_env.legacy_cases``), episode seed first + i for case i of a split.
CASES = ("seeds", "legacy")


@dataclass
class Evaluation:
    """records: one dict per episode in seed order (``EpisodeRecord.to_dict()`` plus ``method``,
    ``train_seed`` and ``decision_ms_batched``, the chunk's mean batched decision time in ms);
    summary: ``crowdnav_env.metrics.summarize`` of the records."""

    records: list[dict[str, Any]]
    summary: dict[str, float]


def case_seeds(cases: str, split: str) -> list[int]:
    """The episode seeds of ``split`` for a case set (see :data:`CASES`)."""
    if cases not in CASES:
        raise ValueError(f"cases must be one of {list(CASES)}, got {cases!r}")
    if cases == "seeds":
        return benchmark_seeds(split)
    if split not in LEGACY_SPLITS:
        raise ValueError(f"split must be one of {sorted(LEGACY_SPLITS)}, got {split!r}")
    first, count = LEGACY_SPLITS[split]
    return list(range(first, first + count))


def _reset_options(cases: str, config: CrowdNavConfig) -> Callable[[int | None], dict[str, Any]] | None:
    """None for seeded episodes; for legacy cases, the options that run the case of each seed."""
    if cases == "seeds":
        return None
    if cases != "legacy":
        raise ValueError(f"cases must be one of {list(CASES)}, got {cases!r}")

    def options(seed: int | None) -> dict[str, Any]:
        for split, (first, count) in LEGACY_SPLITS.items():
            if seed is not None and first <= seed < first + count:
                return {"scenario": legacy_case(seed - first, split, config)}
        raise ValueError(f"seed {seed} is no legacy case; legacy seeds are "
                         f"{ {k: (f, f + n - 1) for k, (f, n) in LEGACY_SPLITS.items()} }")

    return options


def env_settings_for(env: Mapping[str, Any] | CrowdNavConfig) -> dict[str, Any]:
    """``CrowdNavEnv`` keyword arguments from a settings dict or a config (single robot)."""
    kwargs = env.to_dict() if isinstance(env, CrowdNavConfig) else dict(env)
    kwargs.pop("robot_num", None)
    return kwargs


def _run_chunk_with(policy, envs: Sequence[CrowdNavEnv], seeds: Sequence[int], row: str,
                    train_seed: int | None, cases: str = "seeds") -> list[dict[str, Any]]:
    decision = [0.0, 0]
    choose = greedy_chooser(policy)

    def timed(slots, batch):
        t0 = time.perf_counter()
        actions = choose(slots, batch)
        decision[0] += time.perf_counter() - t0
        decision[1] += len(slots)
        return actions

    episodes = run_episodes(envs, seeds, timed, keep_obs=False, record_extra={"method": row, "train_seed": train_seed},
                            reset_options=_reset_options(cases, envs[0].unwrapped.config))
    ms = 1e3 * decision[0] / max(decision[1], 1)
    return [{**ep.record.to_dict(), "decision_ms_batched": ms} for ep in episodes]


def run_chunk(spec: PolicySpec, env_kwargs: dict[str, Any], seeds: list[int],
              cases: str = "seeds") -> list[dict[str, Any]]:
    """Records of ``spec`` on ``seeds`` in lock step, in this process (one torch thread): the unit
    of work a worker process or a Ray task runs."""
    import torch

    torch.set_num_threads(1)
    kwargs = {**env_kwargs, **spec.env_overrides}
    envs = [CrowdNavEnv(**kwargs) for _ in seeds]
    policy = spec.build(envs[0])
    return _run_chunk_with(policy, envs, seeds, spec.row, spec.train_seed, cases)


def chunks(seeds: Sequence[int], size: int = CHUNK) -> list[list[int]]:
    seeds = [int(s) for s in seeds]
    return [seeds[i: i + size] for i in range(0, len(seeds), size)]


def _run_tasks(tasks: list[tuple[PolicySpec, dict[str, Any], list[int], str]], workers: int, backend: str,
               progress: Callable[[int], None] | None, ray_address: str | None) -> list[list[dict[str, Any]]]:
    results: list[list[dict[str, Any]] | None] = [None] * len(tasks)
    if backend == "ray":
        from ..sweep.ray_backend import run_chunks_on_ray

        return run_chunks_on_ray(run_chunk, tasks, progress=progress, address=ray_address)
    if workers == 1:
        for k, task in enumerate(tasks):
            results[k] = run_chunk(*task)
            if progress:
                progress(len(task[2]))
        return results  # type: ignore[return-value]
    with cf.ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("forkserver")) as pool:
        futures = {pool.submit(run_chunk, *task): k for k, task in enumerate(tasks)}
        for fut in cf.as_completed(futures):
            k = futures[fut]
            results[k] = fut.result()
            if progress:
                progress(len(tasks[k][2]))
    return results  # type: ignore[return-value]


def check_specs(specs: Sequence[PolicySpec], env: Mapping[str, Any] | CrowdNavConfig) -> None:
    """Build every spec once in this process: a bad method, setting or missing checkpoint raises
    here, before any work is spread out."""
    env_kwargs = env_settings_for(env)
    for spec in specs:
        spec.build(CrowdNavEnv(**{**env_kwargs, **spec.env_overrides}))


def evaluate_specs(specs: Sequence[PolicySpec], env: Mapping[str, Any] | CrowdNavConfig, seeds: Sequence[int],
                   workers: int | None = None, progress: Callable[[int], None] | None = None,
                   backend: str = "local", ray_address: str | None = None, cases: str = "seeds") -> list[Evaluation]:
    """One :class:`Evaluation` per spec, each over every seed. ``env``: env settings (the specs'
    ``env_overrides`` go on top); ``workers``: processes (default: all cores; 1 runs in this
    process); ``backend``: ``"local"`` or ``"ray"`` (chunks as Ray tasks; ``ray_address`` joins a
    cluster); ``progress(n)`` is called as n more episodes finish; ``cases``: see :data:`CASES`.
    Every spec is built once here first, so a bad method or a missing checkpoint fails before any
    work."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {list(BACKENDS)}, got {backend!r}")
    if cases not in CASES:
        raise ValueError(f"cases must be one of {list(CASES)}, got {cases!r}")
    if workers is None:
        workers = os.cpu_count() or 1
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("evaluate needs at least one seed")
    env_kwargs = env_settings_for(env)
    specs = list(specs)
    check_specs(specs, env_kwargs)
    seed_chunks = chunks(seeds)
    tasks = [(spec, env_kwargs, chunk, cases) for spec in specs for chunk in seed_chunks]
    results = _run_tasks(tasks, workers, backend, progress, ray_address)
    out = []
    for i, spec in enumerate(specs):
        records = [r for chunk in results[i * len(seed_chunks): (i + 1) * len(seed_chunks)] for r in chunk]
        config = CrowdNavConfig.from_kwargs(**{**env_kwargs, **spec.env_overrides})
        out.append(Evaluation(records, summarize(records, config)))
    return out


def evaluate(policy, seeds: Sequence[int], env: Mapping[str, Any] | CrowdNavConfig | None = None, *,
             workers: int | None = 1, envs: Sequence[CrowdNavEnv] | None = None,
             progress: Callable[[int], None] | None = None, backend: str = "local") -> Evaluation:
    """Greedy episodes of ``policy`` on ``seeds``.

    ``policy``: a :class:`PolicySpec` (runs on ``workers`` processes or Ray, see
    :func:`evaluate_specs`), or a policy object with SB3's ``predict`` (runs in this process,
    ``CHUNK`` episodes at a time, or on the given ``envs``). ``env``: env settings (default: the
    policy object's ``config``, with the action type its action space needs)."""
    if isinstance(policy, PolicySpec):
        if envs is not None:
            raise ValueError("envs applies to a policy object; a PolicySpec builds its own envs in each worker")
        if env is None:
            raise ValueError("evaluate(PolicySpec, ...) needs the env settings")
        return evaluate_specs([policy], env, seeds, workers=workers, progress=progress, backend=backend)[0]
    if workers not in (1, None) or backend != "local":
        raise ValueError("a policy object is evaluated in this process: pass a PolicySpec to use workers or Ray")
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("evaluate needs at least one seed")
    if env is None:
        config = getattr(policy, "config", None)
        if config is None:
            raise ValueError("evaluate needs env settings for a policy without a config")
        action_type = "discrete" if getattr(getattr(policy, "action_space", None), "n", None) else "continuous"
        env = {**env_settings_for(config), "action_type": action_type}
    env_kwargs = env_settings_for(env)
    if envs is None:
        envs = [CrowdNavEnv(**env_kwargs) for _ in range(min(CHUNK, len(seeds)))]
    records: list[dict[str, Any]] = []
    method = getattr(policy, "method", type(policy).__name__)
    for chunk in chunks(seeds, len(envs)):
        records += _run_chunk_with(policy, envs[: len(chunk)], chunk, method, None)
        if progress:
            progress(len(chunk))
    return Evaluation(records, summarize(records, envs[0].config))
