"""crowdnav-bench: ORCA, LM-SARL-Linear, RGL-Linear and MP-RGL on the paper's protocol (Table 1).

By default every method runs from its shipped checkpoints (all shipped training seeds) on the 500
test seeds of CrowdCircle-v0, and the table is written with the paper's numbers beside ours:

    crowdnav-bench                                  # the default table
    crowdnav-bench --methods orca mp-rgl-multistep --episodes 100
    crowdnav-bench --human-num 10 --robot-visible --split val
    crowdnav-bench --checkpoint mp-rgl-multistep=runs/x/best.safetensors

Outputs, each written atomically (temporary file, then rename) under ``--out``: ``table.md``
(paper layout, ours beside the paper's), ``summary.json`` (per row and per training seed),
``episodes.csv`` and ``episodes.json`` (one record per episode), ``table.png`` (bar chart).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import os
import sys
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

import crowdnav_env
from crowdnav_env.config import CrowdNavConfig
from crowdnav_env.metrics import SUMMARY_KEYS, summarize

from .common import git_rev, machine_line, write_atomic
from .paper import ORCA_MARGIN_02, TABLE1
from .runner import MethodSpec, evaluate_many

__all__ = ["main", "default_specs", "aggregate", "markdown_table", "write_atomic"]

LEARNED = ("lm-sarl-linear", "rgl-linear", "mp-rgl-onestep", "mp-rgl-multistep")
ALL_METHODS = ("orca",) + LEARNED
ORCA_ENV = {"action_type": "continuous"}  # ORCA is a velocity controller
LABELS = {
    "orca": "ORCA",
    "orca (margin 0.2)": "ORCA (margin 0.2 m)",
    "lm-sarl-linear": "LM-SARL-Linear",
    "rgl-linear": "RGL-Linear",
    "mp-rgl-onestep": "MP-RGL-Onestep",
    "mp-rgl-multistep": "MP-RGL-Multistep (d=2, w=2)",
}


def pretrained_seeds(method: str) -> list[int]:
    """Training seeds of the checkpoints shipped for ``method``."""
    from rgl_agent.pretrained import available

    seeds = available().get(method, [])
    if not seeds:
        raise FileNotFoundError(f"no pretrained checkpoint is shipped for {method!r}; train one with crowdnav-train")
    return seeds


def default_specs(methods: list[str], checkpoints: dict[str, list[str]], train_seeds: list[int] | None, orca_margins: list[float]) -> list[MethodSpec]:
    """The rows to run: ORCA once per margin, each learned method once per checkpoint."""
    specs = []
    for method in methods:
        if method == "orca":
            for margin in orca_margins:
                label = "orca" if margin == 0 else f"orca (margin {margin:g})"
                specs.append(MethodSpec("orca", label=label, policy_kwargs={"safety_margin": margin}, env_overrides=ORCA_ENV))
        elif method in checkpoints:
            for k, path in enumerate(checkpoints[method]):
                specs.append(MethodSpec(method, checkpoint=path, train_seed=k))
        else:
            seeds = train_seeds if train_seeds is not None else pretrained_seeds(method)
            specs.extend(MethodSpec(method, train_seed=s) for s in seeds)
    return specs


def aggregate(records: list[dict[str, Any]], config: CrowdNavConfig) -> dict[str, dict[str, Any]]:
    """Per row: each training seed's summary, and mean and std over training seeds."""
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


def _fmt(mean: float, std: float | None, n: int, digits: int) -> str:
    if mean is None or (isinstance(mean, float) and math.isnan(mean)):
        return "-"
    s = f"{mean:.{digits}f}"
    if std is not None and n > 1:
        s += f" ± {std:.{digits}f}"
    return s


def markdown_table(summary: dict[str, dict[str, Any]], meta: dict[str, Any]) -> str:
    cols = [("success", 2), ("collision", 2), ("extra_time", 2), ("avg_return", 3), ("max_diff", 3)]
    head = "| method | seeds | " + " | ".join(f"{c} (ours) | {c} (paper)" for c, _ in cols) + " | timeout | discomfort /s | d_min in discomfort (m) | path length (m) | disc. return from t=0 |"
    lines = [
        f"# Table 1: {meta['env_id']}, {meta['human_num']} humans, robot {'visible' if meta['robot_visible'] else 'invisible'}, {meta['episodes']} {meta['split']} episodes",
        "",
        f"Command: `{meta['command']}`  ",
        f"Machine: {meta['machine']}; {meta['wall_s']:.0f} s wall with {meta['workers']} worker(s); commit {meta['git']}; {meta['date']}.",
        "",
        "Ours: mean ± std over training seeds (one shipped checkpoint per seed). Paper: Chen et al. 2020, Table 1 (5 training seeds).",
        "",
        head,
        "|" + "---|" * (2 + 2 * len(cols) + 5),
    ]
    for row, s in summary.items():
        m, sd, n = s["mean"], s["std"], s["train_seeds"]
        paper = TABLE1.get(row) or (ORCA_MARGIN_02 if row == "orca (margin 0.2)" else {})
        cells = []
        for c, d in cols:
            cells.append(_fmt(m[c], sd[c], n, d))
            p = paper.get(c)
            cells.append(_fmt(p[0], p[1], 5, d) if p else "-")
        extra = [_fmt(m["timeout"], sd["timeout"], n, 3), _fmt(m["discomfort_per_s"], None, n, 3), _fmt(m["discomfort_min_dist"], None, n, 3),
                 _fmt(m["path_length"], None, n, 2), _fmt(m["discounted_return"], None, n, 3)]
        lines.append(f"| {LABELS.get(row, row)} | {n} | " + " | ".join(cells + extra) + " |")
    return "\n".join(lines) + "\n"


def bar_chart_png(summary: dict[str, dict[str, Any]]) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    metrics = [("success", "Success"), ("collision", "Collision"), ("extra_time", "Extra time (s)"), ("avg_return", "Avg. return")]
    rows = list(summary)
    fig, axes = plt.subplots(1, len(metrics), figsize=(4 * len(metrics), 4))
    x = np.arange(len(rows))
    for ax, (key, title) in zip(axes, metrics):
        ours = [summary[r]["mean"][key] for r in rows]
        err = [summary[r]["std"][key] for r in rows]
        paper = [(TABLE1.get(r) or {}).get(key, (np.nan,))[0] for r in rows]
        ax.bar(x - 0.2, ours, 0.4, yerr=err, label="ours", color="tab:blue")
        ax.bar(x + 0.2, paper, 0.4, label="paper", color="tab:gray")
        ax.set_xticks(x, [LABELS.get(r, r) for r in rows], rotation=45, ha="right", fontsize=7)
        ax.set_title(title)
    axes[0].legend()
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return buf.getvalue()


def _records_csv(records: list[dict[str, Any]]) -> str:
    keys = sorted({k for r in records for k in r})
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys)
    w.writeheader()
    w.writerows(records)
    return buf.getvalue()


def _parse_set(items: list[str]) -> dict[str, Any]:
    out = {}
    for item in items:
        if "=" not in item:
            raise SystemExit(f"--set expects KEY=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        try:
            out[k] = json.loads(v)
        except json.JSONDecodeError:
            out[k] = v
    return out


def _parse_checkpoints(items: list[str]) -> dict[str, list[str]]:
    out: dict[str, list[str]] = defaultdict(list)
    for item in items:
        if "=" not in item:
            raise SystemExit(f"--checkpoint expects METHOD=PATH, got {item!r}")
        m, p = item.split("=", 1)
        out[m].append(p)
    return dict(out)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="crowdnav-bench", description=__doc__.split("\n\n")[0])
    ap.add_argument("--env", default="CrowdCircle-v0", choices=sorted(crowdnav_env.ENV_IDS), help="registered env id")
    ap.add_argument("--human-num", type=int, default=5)
    ap.add_argument("--robot-visible", action="store_true", help="humans see and avoid the robot")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="any other env setting, e.g. time_limit=40")
    ap.add_argument("--split", default="test", choices=["test", "val"])
    ap.add_argument("--episodes", type=int, default=None, help="first N seeds of the split (default: all)")
    ap.add_argument("--methods", nargs="+", default=list(ALL_METHODS), metavar="METHOD", help=f"subset of {list(ALL_METHODS)}")
    ap.add_argument("--train-seeds", type=int, nargs="+", default=None, help="pretrained training seeds (default: all shipped)")
    ap.add_argument("--checkpoint", nargs="*", default=[], metavar="METHOD=PATH", help="evaluate these files instead of the shipped ones")
    ap.add_argument("--orca-margins", type=float, nargs="+", default=[0.0, 0.2], help="ORCA safety margins (m) to report")
    ap.add_argument("--workers", type=int, default=None, help="worker processes (default: all cores)")
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/table1"))
    ap.add_argument("--no-progress", action="store_true")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    bad = [m for m in args.methods if m not in ALL_METHODS]
    if bad:
        raise SystemExit(f"crowdnav-bench: unknown method(s) {bad}; valid methods are {list(ALL_METHODS)}")
    env_kwargs = {**crowdnav_env.ENV_IDS[args.env], "human_num": args.human_num, "robot_visible": args.robot_visible, **_parse_set(args.set)}
    config = CrowdNavConfig.from_kwargs(**env_kwargs)  # validates every setting before any work
    seeds = crowdnav_env.benchmark_seeds(args.split)
    if args.episodes is not None:
        if not 1 <= args.episodes <= len(seeds):
            raise SystemExit(f"crowdnav-bench: --episodes must be in [1, {len(seeds)}] for split {args.split!r}, got {args.episodes}")
        seeds = seeds[: args.episodes]
    try:
        specs = default_specs(args.methods, _parse_checkpoints(args.checkpoint), args.train_seeds, args.orca_margins)
    except (FileNotFoundError, ValueError) as e:
        raise SystemExit(f"crowdnav-bench: {e}") from None
    total = len(specs) * len(seeds)
    bar = None
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(total=total, unit="ep", desc="crowdnav-bench")
    t0 = time.perf_counter()
    try:
        records = evaluate_many(specs, env_kwargs, seeds, workers=args.workers, progress=bar.update if bar else None)
    except (FileNotFoundError, ValueError) as e:
        raise SystemExit(f"crowdnav-bench: {e}") from None
    finally:
        if bar:
            bar.close()
    wall = time.perf_counter() - t0
    summary = aggregate(records, config)
    meta = {
        "command": "crowdnav-bench " + " ".join(sys.argv[1:] if argv is None else argv),
        "env_id": args.env,
        "human_num": args.human_num,
        "robot_visible": args.robot_visible,
        "env_kwargs": env_kwargs,
        "split": args.split,
        "episodes": len(seeds),
        "workers": args.workers or os.cpu_count(),
        "wall_s": wall,
        "machine": machine_line(),
        "git": git_rev(),
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
    }
    out = args.out
    write_atomic(out / "episodes.json", json.dumps(records, indent=1))
    write_atomic(out / "episodes.csv", _records_csv(records))
    write_atomic(out / "summary.json", json.dumps({"meta": meta, "rows": summary}, indent=2))
    try:
        write_atomic(out / "table.png", bar_chart_png(summary))
    except ImportError:
        print("crowdnav-bench: matplotlib is missing, no table.png (pip install 'crowdnav-rgl[render]')", file=sys.stderr)
    table = markdown_table(summary, meta)
    write_atomic(out / "table.md", table)  # last: its presence means the run completed
    print(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
