"""A whole sweep: train the grid's trials as Ray tasks, evaluate the finished ones, gather the table.

The output folder holds one ``crowdnav-train`` run folder per trial (named by
:attr:`~rgl_agent.sweep.grid.Trial.name`), ``sweep.json`` (the grid, and every trial's outcome),
and after the eval stage ``table.md``, ``table.json`` and ``episodes.json``. Running the same sweep
again skips finished trials and resumes the others from their checkpoints.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from crowdnav_env.atomic import atomic_write

from .evaluation import default_meta, evaluate_trials, write_table
from .grid import SweepGrid
from .trial import TrainFn, is_finished, train_run_folder

__all__ = ["STAGES", "SweepReport", "run_sweep"]

STAGES = ("train", "eval", "both")
SweepReport = dict  # {"trials": {name: {...}}, "failed": [...], "table": table.json content or None, "wall_s": s}


def run_sweep(grid: SweepGrid, out: str | Path, stage: str = "both", *, cpus_per_trial: float = 1.0, retries: int = 0,
              stop_after_s: float | None = None, train_fn: TrainFn = train_run_folder,
              on_event: Callable[[str, str], None] | None = None, command: str = "crowdnav-sweep") -> SweepReport:
    """Run the sweep (Ray must be started: :func:`~rgl_agent.sweep.ray_backend.init_ray`).

    stage: "train" (train or resume every unfinished trial), "eval" (evaluate the finished
    trials and write the table) or "both". Returns the report also written to ``sweep.json``:
    per trial its method, seed, settings, row label, training outcome and whether it was
    evaluated; ``failed``: (trial, error's last line, attempts) of every trial that failed or,
    in the eval stage, was not trained."""
    from ..evaluation import evaluate_specs
    from .ray_backend import run_trials

    if stage not in STAGES:
        raise ValueError(f"stage must be one of {list(STAGES)}, got {stage!r}")
    t0 = time.perf_counter()
    out = Path(out).resolve()  # the Ray workers (on a cluster: other machines) get absolute run folders
    trials = grid.trials()
    folders = {t.name: out / t.name for t in trials}
    entries: dict[str, dict[str, Any]] = {
        t.name: {"method": t.method, "seed": t.seed, "settings": dict(t.settings), "label": t.label,
                 "train": None, "evaluated": False} for t in trials}
    report: SweepReport = {"grid": grid.to_dict(), "stage": stage, "trials": entries, "failed": [], "table": None}
    _save(out, report)
    if stage in ("train", "both"):
        outcomes = run_trials(trials, folders, train_fn=train_fn, cpus_per_trial=cpus_per_trial, retries=retries,
                              stop_after_s=stop_after_s, on_event=on_event)
        for name, o in outcomes.items():
            entries[name]["train"] = dataclasses.asdict(o)
            if o.status == "failed":
                report["failed"].append({"trial": name, "error": o.error, "attempts": o.attempts})
        _save(out, report)
    if stage in ("eval", "both"):
        finished = [t for t in trials if is_finished(folders[t.name], t.config)]
        for t in trials:
            if t not in finished and (entries[t.name]["train"] or {}).get("status") != "failed":
                why = "not trained to the end (run the train stage, or re-run to continue)"
                report["failed"].append({"trial": t.name, "error": why, "attempts": 0})
                if on_event:
                    on_event(t.name, why)
        if finished:
            if on_event:
                on_event("eval", f"evaluating {len(finished)} trial(s)")
            results = evaluate_trials(finished, folders, grid.eval,
                                      lambda specs, env, seeds: [
                                          r for e in evaluate_specs(specs, env, seeds, backend="ray")
                                          for r in e.records])
            meta = default_meta(command, time.perf_counter() - t0, _ray_cpus())
            report["table"] = write_table(out, results, grid.eval, meta)
            for t in finished:
                entries[t.name]["evaluated"] = True
    report["wall_s"] = time.perf_counter() - t0
    _save(out, report)
    return report


def _ray_cpus() -> int:
    from .ray_backend import require_ray

    return int(require_ray().cluster_resources().get("CPU", 0))


def _save(out: Path, report: SweepReport) -> None:
    atomic_write(out / "sweep.json", json.dumps(report, indent=2, default=str) + "\n")
