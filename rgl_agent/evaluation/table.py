"""The benchmark table: evaluations grouped into rows (mean and std over training seeds), written as
Markdown (the paper's layout, ours beside the paper's), JSON, CSV and a bar chart."""

from __future__ import annotations

import csv
import io
import math
from collections import defaultdict
from typing import Any

import numpy as np

from crowdnav_env.config import CrowdNavConfig
from crowdnav_env.metrics import SUMMARY_KEYS, summarize

from .paper import TABLE1

__all__ = ["LABELS", "row_label", "aggregate", "markdown_table", "bar_chart_png", "records_csv", "paper_row"]

LABELS = {
    "orca": "ORCA",
    "orca (margin 0.2)": "ORCA (margin 0.2 m)",
    "lm-sarl-linear": "LM-SARL-Linear",
    "rgl-linear": "RGL-Linear",
    "mp-rgl-onestep": "MP-RGL-Onestep",
    "mp-rgl-multistep": "MP-RGL-Multistep (d=2, w=2)",
    "ppo-rgl": "PPO + relational-graph extractor (SB3)",
    "mp-rgl-rc": "MP-RGL-Multistep, robot-centric (d=2, w=2)",
}


def row_label(row: str) -> str:
    """A row's display label: :data:`LABELS` of its method, the checkpoint variant kept in brackets
    (``"rgl-linear (generalist)"`` -> ``"RGL-Linear (generalist)"``, the keys of
    :func:`rgl_agent.evaluation.resolve.row_name`); any other row as it is."""
    if row in LABELS:
        return LABELS[row]
    method, sep, rest = row.partition(" (")
    return f"{LABELS[method]} ({rest}" if sep and method in LABELS else row


def aggregate(records: list[dict[str, Any]], config: CrowdNavConfig) -> dict[str, dict[str, Any]]:
    """Per row (the records' ``method``): each training seed's summary, and the mean and std over
    training seeds, in the order rows first appear."""
    groups: dict[str, dict[Any, list]] = defaultdict(lambda: defaultdict(list))
    for r in records:
        groups[r["method"]][r["train_seed"]].append(r)
    out = {}
    for row, by_seed in groups.items():
        per_seed = {str(s): summarize(recs, config) for s, recs in by_seed.items()}
        mean = {k: float(np.mean([v[k] for v in per_seed.values()])) for k in SUMMARY_KEYS}
        std = {k: float(np.std([v[k] for v in per_seed.values()])) for k in SUMMARY_KEYS}
        out[row] = {"per_seed": per_seed, "mean": mean, "std": std, "train_seeds": len(per_seed)}
    return out


def paper_row(row: str, meta: dict[str, Any]) -> dict[str, tuple]:
    """The paper's numbers for ``row``, only in the paper's setting (5 humans, invisible robot,
    circle crossing, the test split, the default env settings); empty elsewhere."""
    paper_setting = (meta.get("env_id") == "CrowdCircle-v0" and meta.get("human_num") == 5
                     and not meta.get("robot_visible") and meta.get("split") == "test"
                     and set(meta.get("changed", ())) <= {"legacy"})
    if not paper_setting:
        return {}
    return TABLE1.get(row, {})


def _fmt(mean: float | None, std: float | None, n: int, digits: int) -> str:
    if mean is None or (isinstance(mean, float) and math.isnan(mean)):
        return "-"
    s = f"{mean:.{digits}f}"
    if std is not None and n > 1:
        s += f" ± {std:.{digits}f}"
    return s


def markdown_table(summary: dict[str, dict[str, Any]], meta: dict[str, Any]) -> str:
    """The table with its provenance (command, machine, commit, wall time)."""
    cols = [("success", 2), ("collision", 2), ("extra_time", 2), ("avg_return", 3), ("max_diff", 3)]
    head = ("| method | seeds | " + " | ".join(f"{c} (ours) | {c} (paper)" for c, _ in cols)
            + " | timeout | discomfort /s | d_min in discomfort (m) | path length (m) | disc. return from t=0 |")
    visible = "visible" if meta["robot_visible"] else "invisible"
    lines = [
        f"# {meta['env_id']}, {meta['human_num']} humans, robot {visible}, {meta['episodes']} {meta['split']} "
        + ("episodes (the original code's own cases)" if meta.get("cases") == "legacy" else "episodes"),
        "",
        f"Command: `{meta['command']}`  ",
        f"Machine: {meta['machine']}; {meta['wall_s']:.0f} s wall with {meta['workers']} worker(s); "
        f"commit {meta['git']}; {meta['date']}.",
        "",
        "Ours: mean ± std over training seeds (one checkpoint per seed). Paper: Chen et al. 2020, Table 1 "
        "(5 training seeds), shown only in the paper's setting.",
        "",
        head,
        "|" + "---|" * (2 + 2 * len(cols) + 5),
    ]
    for row, s in summary.items():
        m, sd, n = s["mean"], s["std"], s["train_seeds"]
        paper = paper_row(row, meta)
        cells = []
        for c, d in cols:
            cells.append(_fmt(m[c], sd[c], n, d))
            p = paper.get(c)
            cells.append(_fmt(p[0], p[1], 5, d) if p else "-")
        extra = [_fmt(m["timeout"], sd["timeout"], n, 3), _fmt(m["discomfort_per_s"], None, n, 3),
                 _fmt(m["discomfort_min_dist"], None, n, 3), _fmt(m["path_length"], None, n, 2),
                 _fmt(m["discounted_return"], None, n, 3)]
        lines.append(f"| {row_label(row)} | {n} | " + " | ".join(cells + extra) + " |")
    return "\n".join(lines) + "\n"


def bar_chart_png(summary: dict[str, dict[str, Any]], meta: dict[str, Any]) -> bytes:
    """Success, collision, extra time and average return per row (ours, and the paper's where it applies)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    metrics = [("success", "Success"), ("collision", "Collision"), ("extra_time", "Extra time (s)"),
               ("avg_return", "Avg. return")]
    rows = list(summary)
    fig, axes = plt.subplots(1, len(metrics), figsize=(4 * len(metrics), 4))
    x = np.arange(len(rows))
    for ax, (key, title) in zip(axes, metrics):
        ours = [summary[r]["mean"][key] for r in rows]
        err = [summary[r]["std"][key] for r in rows]
        paper = [paper_row(r, meta).get(key, (np.nan,))[0] for r in rows]
        ax.bar(x - 0.2, ours, 0.4, yerr=err, label="ours", color="tab:blue")
        ax.bar(x + 0.2, paper, 0.4, label="paper", color="tab:gray")
        ax.set_xticks(x, [row_label(r) for r in rows], rotation=45, ha="right", fontsize=7)
        ax.set_title(title)
    axes[0].legend()
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return buf.getvalue()


def records_csv(records: list[dict[str, Any]]) -> str:
    """One CSV row per episode record (columns: the union of the records' keys, sorted)."""
    keys = sorted({k for r in records for k in r})
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys)
    w.writeheader()
    w.writerows(records)
    return buf.getvalue()
