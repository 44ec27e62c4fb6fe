"""Everything of the sweep that talks to Ray: starting or joining it, trials as Ray tasks with
retries, and the benchmark's evaluation chunks as Ray tasks.

Ray is imported inside these functions only, so that importing :mod:`rgl_agent` (or the sweep's
grid) never imports it; without Ray installed they raise an ImportError that names the extra.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from crowdnav_env.optional import require

from .grid import Trial
from .trial import TrainFn, error_line, is_finished, run_attempt, train_run_folder

__all__ = ["TrialOutcome", "init_ray", "require_ray", "run_chunks_on_ray", "run_trials"]


def require_ray():
    """The ``ray`` module; ImportError naming the extra to install when it is missing."""
    return require("ray", "crowdnav-sweep (and crowdnav-bench --backend ray)", "distributed")


def init_ray(address: str | None = None, num_cpus: int | None = None) -> bool:
    """Start a local Ray instance (``num_cpus``: default every core) or join the cluster at
    ``address``; reuses an instance this process already started. Returns whether this call
    started it (then the caller shuts it down).

    Its workers start cold and import the trainer with their first trial: preloading it was
    measured to gain nothing (benchmarks/experiments/sweep/README.md)."""
    ray = require_ray()
    if address is not None and num_cpus is not None:
        raise ValueError("num_cpus applies to a local Ray instance only, not with an address (the cluster has its own)")
    if ray.is_initialized():
        return False
    ray.init(address=address, num_cpus=num_cpus, include_dashboard=False, log_to_driver=False,
             logging_level="WARNING")
    return True


@dataclass(frozen=True)
class TrialOutcome:
    """What became of one trial. status: ``skipped`` (already finished), ``done``, ``stopped``
    (the wall-clock budget ran out; resumable) or ``failed`` (after ``attempts`` attempts; error:
    the last line of the last attempt's error). resumed: the first attempt found a checkpoint."""

    name: str
    status: str
    attempts: int
    resumed: bool = False
    wall_s: float = 0.0
    error: str | None = None
    traceback: str | None = None


def run_trials(trials: list[Trial], folders: dict[str, Path], *, train_fn: TrainFn = train_run_folder,
               cpus_per_trial: float = 1.0, retries: int = 0, stop_after_s: float | None = None,
               on_event: Callable[[str, str], None] | None = None) -> dict[str, TrialOutcome]:
    """Run every unfinished trial as a Ray task (``num_cpus=cpus_per_trial``), each failed
    attempt retried up to ``retries`` times (a retry resumes from the run folder's checkpoint).
    ``on_event(trial name, status line)`` is called at every status change. Needs Ray started
    (:func:`init_ray`). ``train_fn`` must be importable by the workers (a module-level function)."""
    if retries < 0:
        raise ValueError(f"retries must be >= 0, got {retries}")
    if cpus_per_trial <= 0:
        raise ValueError(f"cpus_per_trial must be > 0, got {cpus_per_trial}")
    ray = require_ray()
    emit = on_event or (lambda name, line: None)
    task = ray.remote(run_attempt).options(num_cpus=cpus_per_trial, max_retries=0)
    outcomes: dict[str, TrialOutcome] = {}
    pending: dict[Any, tuple[Trial, int]] = {}
    first_resumed: dict[str, bool] = {}

    def submit(trial: Trial, attempt: int) -> None:
        folder = folders[trial.name]
        if attempt == 1:
            first_resumed[trial.name] = (folder / "last.pt").is_file()
        ref = task.remote(train_fn, trial.config, str(folder), stop_after_s)
        pending[ref] = (trial, attempt)
        how = "resuming" if (folder / "last.pt").is_file() else "new"
        emit(trial.name, f"submitted (attempt {attempt}, {how})")

    for trial in trials:
        if is_finished(folders[trial.name], trial.config):
            outcomes[trial.name] = TrialOutcome(trial.name, "skipped", 0)
            emit(trial.name, "skipped (finished before)")
        else:
            submit(trial, 1)
    while pending:
        [ref], _ = ray.wait(list(pending), num_returns=1)
        trial, attempt = pending.pop(ref)
        try:
            result = ray.get(ref)
        except ray.exceptions.RayError as e:  # the worker died, or Ray could not run the task
            result = {"status": "failed", "wall_s": 0.0, "error": error_line(e), "traceback": str(e)}
        if result["status"] == "failed" and attempt <= retries:
            emit(trial.name, f"attempt {attempt} failed: {result['error']}; retrying")
            submit(trial, attempt + 1)
            continue
        outcomes[trial.name] = TrialOutcome(trial.name, result["status"], attempt, first_resumed[trial.name],
                                            result["wall_s"], result["error"], result["traceback"])
        if result["status"] == "failed":
            emit(trial.name, f"failed after {attempt} attempt(s): {result['error']}")
        else:
            emit(trial.name, f"{result['status']} in {result['wall_s']:.1f} s"
                 + (" (budget spent; re-run to continue)" if result["status"] == "stopped" else ""))
    return {t.name: outcomes[t.name] for t in trials}


def run_chunks_on_ray(run_chunk: Callable[..., list[dict[str, Any]]], tasks: list[tuple], *,
                      on_result: Callable[[int, list[dict[str, Any]]], None], address: str | None = None,
                      cpus_per_task: float = 1.0) -> None:
    """``run_chunk(*task)`` for every task as a Ray task; ``on_result(k, records)`` as task k
    finishes: the evaluation backend of :func:`rgl_agent.evaluation.evaluate_jobs` (same chunks,
    same chunk function as the local pool, so the same records). Joins ``address`` or starts a
    local Ray instance if none is running. An exception (of a task or of ``on_result``) cancels
    the tasks still pending."""
    ray = require_ray()
    init_ray(address)
    remote = ray.remote(run_chunk).options(num_cpus=cpus_per_task)
    refs = [remote.remote(*t) for t in tasks]
    index = {ref: k for k, ref in enumerate(refs)}
    left = list(refs)
    try:
        while left:
            done, left = ray.wait(left, num_returns=1)
            on_result(index[done[0]], ray.get(done[0]))
    finally:
        for ref in left:
            ray.cancel(ref)
