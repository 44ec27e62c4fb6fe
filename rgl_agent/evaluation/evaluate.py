"""The one evaluation function: a policy over a list of seeds, batched, across workers.

:func:`evaluate` runs greedy episodes of one policy and returns an :class:`Evaluation`: one record
per episode (``crowdnav_env.metrics.EpisodeRecord`` as a dict, in seed order) and their aggregate
(``crowdnav_env.metrics.summarize``). :func:`evaluate_specs` does the same for several policies
sharing one pool of workers, and :func:`evaluate_jobs` for (policy, env, seeds) jobs that each have
their own env (a suite's worlds), every chunk of every job in one pool. The benchmark table, the
suite, training validation, the render CLI and the result scripts all call these.
:func:`trajectories` runs a job's episodes the same way in this process and hands out every
observation and step info (for analyses of how episodes fail).

Episodes run in lock-step chunks of ``CHUNK`` seeds (one batched ``predict`` per step for the whole
chunk, :func:`rgl_agent.rollout.run_episodes`); chunks are spread over worker processes (or Ray
tasks). The chunking does not depend on the number of workers or the backend, so every worker count
and backend gives exactly the records of a single process. With a
:class:`~rgl_agent.evaluation.chunk_store.ChunkStore`, every finished chunk is written to disk as it
finishes and a resuming store supplies the chunks it holds, so a killed run resumes.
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

from ..rollout import Episode, StepObserver, greedy_chooser, run_episodes
from .chunk_store import ChunkStore, chunk_key, policy_identity
from .resolve import PolicySpec

__all__ = ["Evaluation", "EvalJob", "ChunkPlan", "evaluate", "evaluate_specs", "evaluate_jobs", "plan_chunks",
           "run_plan", "Trajectory", "trajectories",
           "check_specs", "check_jobs", "env_settings_for", "case_seeds", "CHUNK", "BACKENDS", "CASES"]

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


def _chunk_episodes(policy, envs: Sequence[CrowdNavEnv], seeds: Sequence[int], row: str, train_seed: int | None,
                    cases: str = "seeds", keep_obs: bool = False,
                    observe: StepObserver | None = None) -> tuple[list[Episode], float]:
    """One chunk's greedy episodes in lock step, and the mean batched decision time in ms."""
    decision = [0.0, 0]
    choose = greedy_chooser(policy)

    def timed(slots, batch):
        t0 = time.perf_counter()
        actions = choose(slots, batch)
        decision[0] += time.perf_counter() - t0
        decision[1] += len(slots)
        return actions

    episodes = run_episodes(envs, seeds, timed, keep_obs=keep_obs, observe=observe,
                            record_extra={"method": row, "train_seed": train_seed},
                            reset_options=_reset_options(cases, envs[0].unwrapped.config))
    return episodes, 1e3 * decision[0] / max(decision[1], 1)


def _run_chunk_with(policy, envs: Sequence[CrowdNavEnv], seeds: Sequence[int], row: str,
                    train_seed: int | None, cases: str = "seeds") -> list[dict[str, Any]]:
    episodes, ms = _chunk_episodes(policy, envs, seeds, row, train_seed, cases)
    return [{**ep.record.to_dict(), "decision_ms_batched": ms} for ep in episodes]


def _chunk_setup(spec: PolicySpec, env_kwargs: Mapping[str, Any], n: int) -> tuple[list[CrowdNavEnv], Any]:
    """``n`` envs of ``env_kwargs`` with the spec's ``env_overrides`` on top, and the spec's policy for them."""
    kwargs = {**env_kwargs, **spec.env_overrides}
    envs = [CrowdNavEnv(**kwargs) for _ in range(n)]
    return envs, spec.build(envs[0])


def run_chunk(spec: PolicySpec, env_kwargs: dict[str, Any], seeds: list[int],
              cases: str = "seeds") -> list[dict[str, Any]]:
    """Records of ``spec`` on ``seeds`` in lock step, in this process (one torch thread): the unit
    of work a worker process or a Ray task runs."""
    import torch

    torch.set_num_threads(1)
    envs, policy = _chunk_setup(spec, env_kwargs, len(seeds))
    return _run_chunk_with(policy, envs, seeds, spec.row, spec.train_seed, cases)


def chunks(seeds: Sequence[int], size: int = CHUNK) -> list[list[int]]:
    seeds = [int(s) for s in seeds]
    return [seeds[i: i + size] for i in range(0, len(seeds), size)]


#: One unit of work: (spec, env settings, seeds, cases), the arguments of :func:`run_chunk`.
Task = tuple[PolicySpec, dict[str, Any], list[int], str]


def _run_tasks(tasks: list[Task], workers: int, backend: str, on_result: Callable[[int, list[dict[str, Any]]], None],
               ray_address: str | None) -> None:
    """``run_chunk(*task)`` for every task in one pool (or one Ray run); ``on_result(k, records)``
    as task k finishes, in finishing order. An exception (of a task or of ``on_result``) cancels
    the tasks not started yet, so a stopped run does not keep working for nothing."""
    if not tasks:  # everything came from a chunk store: start no pool and no Ray
        return
    if backend == "ray":
        from ..sweep.ray_backend import run_chunks_on_ray

        run_chunks_on_ray(run_chunk, tasks, on_result=on_result, address=ray_address)
        return
    if workers == 1:
        for k, task in enumerate(tasks):
            on_result(k, run_chunk(*task))
        return
    pool = cf.ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("forkserver"))
    try:
        futures = {pool.submit(run_chunk, *task): k for k, task in enumerate(tasks)}
        for fut in cf.as_completed(futures):
            on_result(futures[fut], fut.result())
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def check_specs(specs: Sequence[PolicySpec], env: Mapping[str, Any] | CrowdNavConfig) -> None:
    """Build every spec once in this process: a bad method, setting or missing checkpoint raises
    here, before any work is spread out."""
    env_kwargs = env_settings_for(env)
    for spec in specs:
        spec.build(CrowdNavEnv(**{**env_kwargs, **spec.env_overrides}))


@dataclass(frozen=True)
class EvalJob:
    """One policy in one env over seeds. env_kwargs: env settings (the spec's ``env_overrides``
    go on top); seeds: episode seeds, in the order of the records."""

    spec: PolicySpec
    env_kwargs: Mapping[str, Any]
    seeds: tuple[int, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "seeds", tuple(int(s) for s in self.seeds))
        if not self.seeds:
            raise ValueError("evaluate needs at least one seed")
        object.__setattr__(self, "env_kwargs", env_settings_for(self.env_kwargs))


@dataclass
class ChunkPlan:
    """Every chunk of every job, and which of them a chunk store already holds.

    tasks: the chunks, job by job, each job's in seed order; job_of: the job of each task;
    keys: each task's :func:`~rgl_agent.evaluation.chunk_store.chunk_key` (None without a store);
    stored: task index -> records reused from the store."""

    jobs: list[EvalJob]
    tasks: list[Task]
    job_of: list[int]
    keys: list[dict[str, Any] | None]
    stored: dict[int, list[dict[str, Any]]]
    store: ChunkStore | None = None

    @property
    def episodes(self) -> int:
        return sum(len(t[2]) for t in self.tasks)

    @property
    def reused_episodes(self) -> int:
        return sum(len(self.tasks[k][2]) for k in self.stored)

    @property
    def missing(self) -> list[int]:
        """Indices of the tasks to run."""
        return [k for k in range(len(self.tasks)) if k not in self.stored]


def plan_chunks(jobs: Sequence[EvalJob], cases: str = "seeds", store: ChunkStore | None = None) -> ChunkPlan:
    """Split every job into chunks of ``CHUNK`` seeds; with a resuming ``store``, take the records
    of every chunk it holds (see :mod:`rgl_agent.evaluation.chunk_store`)."""
    if cases not in CASES:
        raise ValueError(f"cases must be one of {list(CASES)}, got {cases!r}")
    jobs = list(jobs)
    tasks: list[Task] = []
    job_of: list[int] = []
    for j, job in enumerate(jobs):
        for chunk in chunks(job.seeds):
            tasks.append((job.spec, dict(job.env_kwargs), chunk, cases))
            job_of.append(j)
    keys: list[dict[str, Any] | None] = [None] * len(tasks)
    stored = {}
    if store is not None:
        identities: dict[int, dict[str, Any]] = {}  # by spec object: each checkpoint file is hashed once
        for k, (spec, env_kwargs, seeds, _) in enumerate(tasks):
            if id(spec) not in identities:
                identities[id(spec)] = policy_identity(spec)
            keys[k] = chunk_key(spec, env_kwargs, seeds, cases, identities[id(spec)])
        for k, key in enumerate(keys):
            records = store.load(key)  # type: ignore[arg-type]
            if records is not None:
                stored[k] = records
    return ChunkPlan(jobs, tasks, job_of, keys, stored, store)


def run_plan(plan: ChunkPlan, workers: int | None = None, backend: str = "local",
             progress: Callable[[int], None] | None = None, ray_address: str | None = None) -> list[Evaluation]:
    """Run the plan's missing chunks, all in one pool of ``workers`` processes (default: all
    cores) or one Ray run, writing each to the plan's store as it finishes; one
    :class:`Evaluation` per job, in job order. ``progress(n)``: n more episodes ran (the reused
    ones are :attr:`ChunkPlan.reused_episodes`)."""
    workers = _check_run_settings(workers, backend)
    results: dict[int, list[dict[str, Any]]] = dict(plan.stored)
    missing = plan.missing

    def finished(i: int, records: list[dict[str, Any]]) -> None:
        k = missing[i]
        results[k] = records
        if plan.store is not None:
            plan.store.save(plan.keys[k], records)  # type: ignore[arg-type]
        if progress:
            progress(len(records))

    _run_tasks([plan.tasks[k] for k in missing], workers, backend, finished, ray_address)
    per_job: list[list[dict[str, Any]]] = [[] for _ in plan.jobs]
    for k, j in enumerate(plan.job_of):  # tasks are job by job in seed order: records keep that order
        per_job[j].extend(results[k])
    out = []
    for job, records in zip(plan.jobs, per_job):
        config = CrowdNavConfig.from_kwargs(**{**job.env_kwargs, **job.spec.env_overrides})
        out.append(Evaluation(records, summarize(records, config)))
    return out


def _check_run_settings(workers: int | None, backend: str) -> int:
    """The worker count (default: every core), after checking it and ``backend``."""
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {list(BACKENDS)}, got {backend!r}")
    if workers is None:
        workers = os.cpu_count() or 1
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    return workers


def check_jobs(jobs: Sequence[EvalJob]) -> None:
    """:func:`check_specs` for every job's spec in its env (each distinct pair once)."""
    seen = set()
    for job in jobs:
        # a spec holds mappings (unhashable): the same spec object in the same settings is one pair
        pair = (id(job.spec), repr(sorted(job.env_kwargs.items())))
        if pair not in seen:
            seen.add(pair)
            check_specs([job.spec], job.env_kwargs)


def evaluate_jobs(jobs: Sequence[EvalJob], workers: int | None = None, progress: Callable[[int], None] | None = None,
                  backend: str = "local", ray_address: str | None = None, cases: str = "seeds",
                  store: ChunkStore | None = None) -> list[Evaluation]:
    """One :class:`Evaluation` per job, every chunk of every job in one pool of ``workers``
    processes (default: all cores; 1 runs in this process) or one Ray run (``backend="ray"``,
    ``ray_address`` joins a cluster), so workers stay busy across jobs. ``store``: a
    :class:`~rgl_agent.evaluation.chunk_store.ChunkStore` that receives every finished chunk and,
    when resuming, supplies the chunks it holds. ``progress(n)``: n more episodes ran. Every spec
    is built once per env first, so a bad method or a missing checkpoint fails before any work."""
    workers = _check_run_settings(workers, backend)
    if cases not in CASES:  # before check_jobs builds every spec
        raise ValueError(f"cases must be one of {list(CASES)}, got {cases!r}")
    jobs = list(jobs)
    check_jobs(jobs)
    return run_plan(plan_chunks(jobs, cases, store), workers, backend, progress, ray_address)


def evaluate_specs(specs: Sequence[PolicySpec], env: Mapping[str, Any] | CrowdNavConfig, seeds: Sequence[int],
                   workers: int | None = None, progress: Callable[[int], None] | None = None,
                   backend: str = "local", ray_address: str | None = None, cases: str = "seeds",
                   store: ChunkStore | None = None) -> list[Evaluation]:
    """One :class:`Evaluation` per spec, each over every seed in the env ``env`` (settings; the
    specs' ``env_overrides`` go on top): :func:`evaluate_jobs` of one job per spec. ``cases``:
    see :data:`CASES`."""
    seeds = tuple(int(s) for s in seeds)
    if not seeds:
        raise ValueError("evaluate needs at least one seed")
    env_kwargs = env_settings_for(env)
    jobs = [EvalJob(spec, env_kwargs, seeds) for spec in specs]
    return evaluate_jobs(jobs, workers, progress, backend, ray_address, cases, store)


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


@dataclass
class Trajectory:
    """One episode of :func:`trajectories`. episode: the rollout's episode, with its T + 1
    observations (``obs``, world frame: ``obs[t]["robot"][:2]`` is the robot's position in m before
    step t, ``[5:7]`` its goal), T actions and rewards, and its ``record`` (the metrics
    :func:`evaluate` reports, without the decision time); infos: the T step ``info`` dicts
    (``event``; ``min_dist`` and, in worlds with obstacles, ``min_dist_agents`` and
    ``min_dist_obstacles``, in m)."""

    episode: Episode
    infos: list[dict[str, Any]]


def trajectories(spec: PolicySpec, env_kwargs: Mapping[str, Any], seeds: Sequence[int],
                 cases: str = "seeds") -> list[Trajectory]:
    """The episodes :func:`evaluate_jobs` runs for ``EvalJob(spec, env_kwargs, seeds)``, with every
    observation and step info kept, in this process (the caller sets the torch threads): the same
    env settings (the spec's ``env_overrides`` on top), the same chunks of ``CHUNK`` seeds in lock
    step and the same greedy actions, so the same seeds give the same episodes as an evaluation of
    those seeds. In seed order."""
    if cases not in CASES:
        raise ValueError(f"cases must be one of {list(CASES)}, got {cases!r}")
    job = EvalJob(spec, env_kwargs, tuple(seeds))  # the seeds and settings as an evaluation takes them
    out: list[Trajectory] = []
    for chunk in chunks(job.seeds):
        envs, policy = _chunk_setup(spec, job.env_kwargs, len(chunk))
        infos: list[list[dict[str, Any]]] = [[] for _ in chunk]

        def keep_info(slot: int, env, action, info: dict[str, Any], infos=infos) -> None:
            infos[slot].append(dict(info))

        episodes, _ = _chunk_episodes(policy, envs, chunk, spec.row, spec.train_seed, cases, keep_obs=True,
                                      observe=keep_info)
        out.extend(Trajectory(ep, ep_infos) for ep, ep_infos in zip(episodes, infos))
    return out
