"""The generalisation suite: every method over a fixed set of worlds beyond the paper's setting.

A *world* is a registered env id plus settings. :data:`GENERALISATION` holds the suite: circle
crossing with 0, 5, 10, 15 and 20 humans, square crossing with 10, the robot visible to 5 humans,
and the three worlds with static obstacles (corridor, doorway, obstacle field). :func:`run_suite`
evaluates every policy spec in every world with the one evaluation function and returns, per
(row, world), the mean and std over training seeds of the table's metrics; :func:`write_suite`
writes them as ``suite.md`` (method x world, one table per metric), ``suite.json``, ``episodes.json``
and ``suite.png`` (heat maps). The paper's numbers appear only in the paper's own world.

Every (world, spec, seed chunk) of the suite goes through one pool of workers (or one Ray run), so
the workers stay busy across worlds instead of waiting for each world's slowest chunk, and a chunk
store (:mod:`rgl_agent.evaluation.chunk_store`) keeps every finished chunk so that a killed suite
resumes with the chunks still missing.
"""

from __future__ import annotations

import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from crowdnav_env import ENV_IDS, CrowdNavConfig
from crowdnav_env.atomic import atomic_write

from .chunk_store import ChunkStore
from .evaluate import EvalJob, Evaluation, evaluate_jobs
from .paper import TABLE1
from .resolve import PolicySpec
from .table import aggregate, row_label

__all__ = ["World", "GENERALISATION", "SUITES", "SUITE_METRICS", "run_suite", "suite_jobs", "suite_result",
           "write_suite", "suite_markdown"]


@dataclass(frozen=True)
class World:
    """name: the column label; env_id: a registered id; settings: env settings on top of the id's."""

    name: str
    env_id: str
    settings: Mapping[str, Any] = field(default_factory=dict)

    def env_kwargs(self) -> dict[str, Any]:
        return {**ENV_IDS[self.env_id], **dict(self.settings)}

    @property
    def is_paper_setting(self) -> bool:
        return self.env_id == "CrowdCircle-v0" and dict(self.settings) in ({}, {"human_num": 5})


GENERALISATION = (
    World("circle, 0 humans", "CrowdCircle-v0", {"human_num": 0}),
    World("circle, 5 humans (paper)", "CrowdCircle-v0", {"human_num": 5}),
    World("circle, 10 humans", "CrowdCircle-v0", {"human_num": 10}),
    World("circle, 15 humans", "CrowdCircle-v0", {"human_num": 15}),
    World("circle, 20 humans", "CrowdCircle-v0", {"human_num": 20}),
    World("square, 10 humans", "CrowdSquare-v0", {"human_num": 10}),
    World("visible robot, 5 humans", "CrowdCircle-v0", {"robot_visible": True}),
    World("corridor", "CrowdCorridor-v0"),
    World("doorway", "CrowdDoorway-v0"),
    World("obstacle field", "CrowdObstacles-v0"),
)

SUITES = {"generalisation": GENERALISATION}

#: (metric, digits, heat-map colour map: higher is better -> "viridis", lower -> "viridis_r")
SUITE_METRICS = (("success", 2, "viridis"), ("collision", 2, "viridis_r"), ("extra_time", 2, "viridis_r"),
                 ("avg_return", 3, "viridis"))


def suite_jobs(specs: Sequence[PolicySpec], worlds: Sequence[World], seeds: Sequence[int]) -> list[EvalJob]:
    """Every spec in every world on ``seeds``: world by world, the specs in order within each."""
    return [EvalJob(spec, world.env_kwargs(), tuple(seeds)) for world in worlds for spec in specs]


def suite_result(worlds: Sequence[World], evaluations: Sequence[Evaluation]) -> dict[str, Any]:
    """The suite's result from the evaluations of :func:`suite_jobs` (in its order): ``{"worlds":
    [...], "rows": {row: {world: {"mean", "std", "train_seeds", "per_seed"}}}, "records": [...]}``
    (records carry their world)."""
    if not worlds or len(evaluations) % len(worlds):
        raise ValueError(f"{len(evaluations)} evaluations do not split over {len(worlds)} worlds")
    per_world = len(evaluations) // len(worlds)
    rows: dict[str, dict[str, Any]] = {}
    records: list[dict[str, Any]] = []
    for w, world in enumerate(worlds):
        world_records = [{**r, "world": world.name} for e in evaluations[w * per_world: (w + 1) * per_world]
                         for r in e.records]
        records.extend(world_records)
        for row, summary in aggregate(world_records, CrowdNavConfig.from_kwargs(**world.env_kwargs())).items():
            rows.setdefault(row, {})[world.name] = summary
    return {"worlds": [w.name for w in worlds], "rows": rows, "records": records}


def run_suite(specs: Sequence[PolicySpec], worlds: Sequence[World], seeds: Sequence[int], workers: int | None = None,
              backend: str = "local", progress: Callable[[int], None] | None = None, ray_address: str | None = None,
              store: ChunkStore | None = None) -> dict[str, Any]:
    """Every spec in every world on ``seeds``, every chunk of the suite in one pool (or one Ray
    run, see :func:`~rgl_agent.evaluation.evaluate.evaluate_jobs`; ``store`` keeps finished
    chunks and, when resuming, supplies them). Returns :func:`suite_result`."""
    evaluations = evaluate_jobs(suite_jobs(specs, worlds, seeds), workers=workers, progress=progress,
                                backend=backend, ray_address=ray_address, store=store)
    return suite_result(worlds, evaluations)


def _cell(s: dict[str, Any] | None, metric: str, digits: int) -> str:
    if s is None or s["mean"][metric] is None or math.isnan(s["mean"][metric]):
        return "-"
    text = f"{s['mean'][metric]:.{digits}f}"
    return text + (f" ± {s['std'][metric]:.{digits}f}" if s["train_seeds"] > 1 else "")


def suite_markdown(result: dict[str, Any], worlds: Sequence[World], meta: dict[str, Any]) -> str:
    """One method x world table per metric; the paper's number beside ours in its own world only."""
    names = [w.name for w in worlds]
    paper_world = next((w.name for w in worlds if w.is_paper_setting), None)
    lines = [f"# Generalisation suite: {meta['episodes']} {meta['split']} episodes per world", "",
             f"Command: `{meta['command']}`  ",
             f"Machine: {meta['machine']}; {meta['wall_s']:.0f} s wall with {meta['workers']} worker(s); "
             f"commit {meta['git']}; {meta['date']}.", "",
             "Mean ± std over training seeds (one checkpoint per seed). Paper: Chen et al. 2020, Table 1, in its own "
             "world only.", ""]
    for metric, digits, _ in SUITE_METRICS:
        lines += [f"## {metric}", "", "| method | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
        for row, by_world in result["rows"].items():
            cells = []
            for name in names:
                cell = _cell(by_world.get(name), metric, digits)
                paper = TABLE1.get(row, {}).get(metric)
                if name == paper_world and paper:
                    cell += f" (paper {paper[0]:.{digits}f})"
                cells.append(cell)
            lines.append(f"| {row_label(row)} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def suite_png(result: dict[str, Any], worlds: Sequence[World]) -> bytes:
    """Heat maps, one per metric: methods down, worlds across, the mean in each cell."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [w.name for w in worlds]
    rows = list(result["rows"])
    height = len(SUITE_METRICS) * (1.6 + 0.3 * len(rows))  # inches: tick labels and titles, then one band a row
    fig, axes = plt.subplots(len(SUITE_METRICS), 1, figsize=(1.2 * len(names) + 3, height))
    for ax, (metric, digits, cmap) in zip(np.atleast_1d(axes), SUITE_METRICS):
        grid = np.array([[result["rows"][r].get(n, {}).get("mean", {}).get(metric, np.nan) for n in names]
                         for r in rows], dtype=float)
        ax.imshow(grid, cmap=cmap, aspect="auto")
        for i in range(len(rows)):
            for j in range(len(names)):
                if np.isfinite(grid[i, j]):
                    ax.text(j, i, f"{grid[i, j]:.{digits}f}", ha="center", va="center", fontsize=7,
                            bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.7})
        ax.set_xticks(range(len(names)), names, rotation=30, ha="right", fontsize=7)
        ax.set_yticks(range(len(rows)), [row_label(r) for r in rows], fontsize=7)
        ax.set_title(metric, fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return buf.getvalue()


def write_suite(out: Path, result: dict[str, Any], worlds: Sequence[World], meta: dict[str, Any]) -> str:
    """``suite.json``, ``episodes.json``, ``suite.png`` (when matplotlib is installed) and, last,
    ``suite.md`` under ``out``, each atomically. Returns the Markdown."""
    atomic_write(out / "episodes.json", json.dumps(result["records"], indent=1))
    doc = {"meta": meta, "worlds": [{"name": w.name, "env_id": w.env_id, "settings": dict(w.settings)} for w in worlds],
           "rows": result["rows"]}
    atomic_write(out / "suite.json", json.dumps(doc, indent=2))
    try:
        atomic_write(out / "suite.png", suite_png(result, worlds))
    except ImportError:
        pass
    text = suite_markdown(result, worlds, meta)
    atomic_write(out / "suite.md", text)
    return text
