"""The sweep's eval stage: each trained trial's checkpoint on the benchmark seeds, gathered into
the benchmark's table (one row per method and settings point, mean +- std over training seeds).

The evaluation and the table are the benchmark's own (:mod:`rgl_agent.evaluation`). Nothing here
imports ray: the function that evaluates is passed in.
"""

from __future__ import annotations

import json
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import crowdnav_env
from crowdnav_env.atomic import atomic_write
from crowdnav_env.config import CrowdNavConfig

from ..evaluation import PolicySpec
from ..evaluation.provenance import git_rev, machine_line
from ..evaluation.table import aggregate, markdown_table
from .grid import EvalSettings, Trial

__all__ = ["TABLE_FILES", "EvaluateFn", "default_meta", "evaluate_trials", "trial_spec", "write_table"]

#: ``evaluate(specs, env_kwargs, seeds) -> records``, one record per (spec, seed) in that order.
EvaluateFn = Callable[[list, dict, list], list]

#: What the eval stage writes under the sweep's output folder.
TABLE_FILES = ("table.md", "table.json", "episodes.json")


def trial_spec(trial: Trial, folder: Path, checkpoint: str):
    """The benchmark row source of a trained trial: its ``checkpoint`` ("best" or "final") policy
    file, labelled with the trial's row, with the trial's seed as the training seed."""
    path = Path(folder) / f"{checkpoint}.safetensors"
    return PolicySpec(trial.method, label=trial.label, checkpoint=str(path), train_seed=trial.seed)


def _env_key(trial: Trial) -> str:
    """The trial's env as the single-robot env's keyword arguments (canonical JSON)."""
    kwargs = trial.config.env.to_dict()
    kwargs.pop("robot_num", None)  # the single-robot env takes no robot count
    return json.dumps(kwargs, sort_keys=True)


def evaluate_trials(trials: list[Trial], folders: dict[str, Path], settings: EvalSettings,
                    evaluate: EvaluateFn) -> list[tuple[dict[str, Any], list[dict[str, Any]]]]:
    """Evaluate every trial's checkpoint: one ``evaluate`` call per distinct env of the trials
    (trials that share the env share the call). Returns (env settings, records) per env."""
    seeds = crowdnav_env.benchmark_seeds(settings.split)
    if settings.episodes is not None:
        if settings.episodes > len(seeds):
            raise ValueError(f"eval episodes must be <= {len(seeds)} for split {settings.split!r}, "
                             f"got {settings.episodes}")
        seeds = seeds[: settings.episodes]
    groups: dict[str, list[Trial]] = defaultdict(list)
    for t in trials:
        groups[_env_key(t)].append(t)
    out = []
    for key, members in groups.items():
        env_kwargs = json.loads(key)
        specs = [trial_spec(t, folders[t.name], settings.checkpoint) for t in members]
        out.append((env_kwargs, evaluate(specs, env_kwargs, seeds)))
    return out


def _env_id(config: CrowdNavConfig) -> str:
    for env_id, kwargs in crowdnav_env.ENV_IDS.items():
        if all(getattr(config, k) == v for k, v in kwargs.items()):
            return env_id
    return config.scenario


def write_table(out: Path, results: list[tuple[dict[str, Any], list[dict[str, Any]]]], settings: EvalSettings,
                meta: dict[str, Any]) -> dict[str, Any]:
    """Write ``table.md`` (the benchmark's table, one section per env), ``table.json`` (per env:
    meta and rows) and ``episodes.json`` (every record) under ``out``, each atomically;
    returns the table.json content. ``meta`` holds command, wall_s, workers, machine, git, date."""
    sections, tables, records_all = [], [], []
    for env_kwargs, records in results:
        config = CrowdNavConfig.from_kwargs(**env_kwargs)
        summary = aggregate(records, config)
        m = {**meta, "env_id": _env_id(config), "human_num": config.human_num, "robot_visible": config.robot_visible,
             "env_kwargs": env_kwargs, "split": settings.split, "checkpoint": settings.checkpoint,
             "episodes": len({r["seed"] for r in records})}
        sections.append(markdown_table(summary, m))
        tables.append({"meta": m, "rows": summary})
        records_all.extend(records)
    doc = {"tables": tables}
    out.mkdir(parents=True, exist_ok=True)
    atomic_write(out / "episodes.json", json.dumps(records_all, indent=1))
    atomic_write(out / "table.json", json.dumps(doc, indent=2))
    atomic_write(out / "table.md", "\n".join(sections))
    return doc


def default_meta(command: str, wall_s: float, workers: int) -> dict[str, Any]:
    """The table header's run facts (what :func:`write_table` needs besides the env)."""
    return {
        "command": command,
        "wall_s": wall_s,
        "workers": workers,
        "machine": machine_line(),
        "git": git_rev(Path(__file__)),
        "date": time.strftime("%Y-%m-%d"),
    }
