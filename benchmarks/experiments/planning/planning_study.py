"""The planning-budget study: MP-RGL checkpoints tested at depths 1, 2, 3 and widths 1, 2, 3.

The paper reports MP-RGL-Onestep tested with d=2, w=2 improving its extra time from 2.15 s to
2.06 s and its average return from 0.551 to 0.572. For every (checkpoint, d, w) this runs the
test episodes and measures the decision latency of one observation (one torch thread), then
writes ``planning.md``, ``planning.json`` and ``planning.png`` (quality against decision time).
At d = 1 the width does not change the decision (the argmax over the top-w one-step scores is
the argmax over all), so d = 1 is run once. The files go into ``--out`` (default: this script's
folder, ``benchmarks/experiments/planning``), each written atomically.

    python benchmarks/experiments/planning/planning_study.py                 # shipped checkpoints, 500 test seeds
    python benchmarks/experiments/planning/planning_study.py --episodes 100 --methods mp-rgl-onestep
"""

from __future__ import annotations

import io
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

import crowdnav_env
from crowdnav_env.atomic import atomic_write
from crowdnav_env.config import CrowdNavConfig
from crowdnav_env.gym_env import CrowdNavEnv
from rgl_agent.cli_common import ArgumentParser, CLIError, int_at_least, run, writable_dir
from rgl_agent.evaluation import PolicySpec, evaluate_specs
from rgl_agent.evaluation.cli import parse_checkpoints, pretrained_seeds
from rgl_agent.evaluation.paper import PLANNING
from rgl_agent.evaluation.provenance import git_rev, machine_line
from rgl_agent.evaluation.table import aggregate

HERE = Path(__file__).resolve().parent
PROG = "python benchmarks/experiments/planning/planning_study.py"
BUDGETS = [(1, 1)] + [(d, w) for d in (2, 3) for w in (1, 2, 3)]


def decision_latency_ms(spec: PolicySpec, env_kwargs: dict[str, Any], n: int = 100, seed: int = 0) -> float:
    """Median wall time of one unbatched ``predict`` in ms (one torch thread), over ``n``
    observations drawn from an episode driven by the policy itself."""
    import torch

    torch.set_num_threads(1)
    env = CrowdNavEnv(**env_kwargs)
    policy = spec.build(env)
    obs, _ = env.reset(seed=seed)
    times = []
    episode = seed
    for _ in range(n):
        t0 = time.perf_counter()
        action, _ = policy.predict(obs, deterministic=True)
        times.append(time.perf_counter() - t0)
        obs, _, term, trunc, _ = env.step(int(action) if np.ndim(action) == 0 else action)
        if term or trunc:
            episode += 1
            obs, _ = env.reset(seed=episode)
    return 1e3 * float(np.median(times))


def _body(argv: list[str] | None) -> int:
    ap = ArgumentParser(prog=PROG, description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--methods", nargs="+", default=["mp-rgl-onestep", "mp-rgl-multistep"])
    ap.add_argument("--checkpoint", nargs="*", default=[], metavar="METHOD=PATH")
    ap.add_argument("--train-seeds", type=int, nargs="+", default=None)
    ap.add_argument("--episodes", type=int_at_least(1), default=500)
    ap.add_argument("--workers", type=int_at_least(1), default=None)
    ap.add_argument("--out", type=Path, default=HERE, help="output folder (default: %(default)s)")
    args = ap.parse_args(argv)
    bad = [m for m in args.methods if m not in ("mp-rgl-onestep", "mp-rgl-multistep")]
    if bad:
        raise CLIError(f"methods must be mp-rgl-onestep or mp-rgl-multistep, got {bad}")
    out = writable_dir(args.out)
    checkpoints = parse_checkpoints(args.checkpoint)
    env_kwargs = dict(crowdnav_env.ENV_IDS["CrowdCircle-v0"])
    config = CrowdNavConfig.from_kwargs(**env_kwargs)
    seeds = crowdnav_env.benchmark_seeds("test")[: args.episodes]
    specs = []
    for method in args.methods:
        sources = (
            [dict(checkpoint=p, train_seed=k) for k, p in enumerate(checkpoints[(method, "specialist")])]
            if (method, "specialist") in checkpoints
            else [dict(train_seed=s)
                  for s in (args.train_seeds if args.train_seeds is not None else pretrained_seeds(method))]
        )
        for d, w in BUDGETS:
            for src in sources:
                specs.append(PolicySpec(method, label=f"{method} d={d} w={w}", policy_kwargs={"depth": d, "width": w},
                                        **src))
    t0 = time.perf_counter()
    records = [r for e in evaluate_specs(specs, env_kwargs, seeds, workers=args.workers) for r in e.records]
    summary = aggregate(records, config)
    latency = {}
    for spec in specs:
        if spec.row not in latency:  # one checkpoint per row is enough for timing
            latency[spec.row] = decision_latency_ms(spec, env_kwargs)
    wall = time.perf_counter() - t0
    rows = []
    for spec_row, s in summary.items():
        method, d, w = spec_row.split(" ")
        d, w = int(d[2:]), int(w[2:])
        paper = PLANNING.get((method, d, w), {})
        rows.append({"method": method, "depth": d, "width": w, "latency_ms": latency[spec_row],
                     "train_seeds": s["train_seeds"],
                     **{k: s["mean"][k] for k in ("success", "collision", "timeout", "extra_time", "avg_return")},
                     **{f"{k}_std": s["std"][k] for k in ("success", "collision", "extra_time", "avg_return")},
                     "paper_extra_time": paper.get("extra_time"), "paper_avg_return": paper.get("avg_return")})
    command = f"{PROG} " + " ".join(sys.argv[1:] if argv is None else argv)
    lines = [
        f"# Planning budget: depth x width, {len(seeds)} test episodes of CrowdCircle-v0",
        "",
        f"Command: `{command}`  ",
        f"Machine: {machine_line()}; {wall:.0f} s wall; commit {_script_rev()}; {time.strftime('%Y-%m-%d')}.",
        "Latency: median ms of one unbatched decision, one torch thread. "
        "Quality: mean ± std over training seeds (no ± with one seed).",
        "",
        "| checkpoint | d | w | ms/decision | success | collision | extra time (s) | avg. return | paper extra time "
        "| paper avg. return |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        def cell(key: str, digits: int) -> str:
            spread = f" ± {r[key + '_std']:.{digits}f}" if r["train_seeds"] > 1 else ""
            return f"{r[key]:.{digits}f}{spread}"

        lines.append(
            f"| {r['method']} | {r['depth']} | {r['width']} | {r['latency_ms']:.2f} | {cell('success', 3)} "
            f"| {cell('collision', 3)} | {cell('extra_time', 2)} | {cell('avg_return', 3)} "
            f"| {r['paper_extra_time'] or '-'} | {r['paper_avg_return'] or '-'} |"
        )
    atomic_write(out / "planning.json", json.dumps({"command": command, "rows": rows, "summary": summary}, indent=2))
    atomic_write(out / "planning.png", _plot(rows))
    atomic_write(out / "planning.md", "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


def main(argv: list[str] | None = None) -> int:
    return run(PROG, _body, argv)


def _script_rev() -> str:
    """The commit of the checkout this script is in (not of the current folder)."""
    return git_rev(HERE)


def _plot(rows: list[dict[str, Any]]) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for method in sorted({r["method"] for r in rows}):
        rs = [r for r in rows if r["method"] == method]
        for ax, key, title in ((axes[0], "avg_return", "Avg. return"), (axes[1], "extra_time", "Extra time (s)")):
            ax.plot([r["latency_ms"] for r in rs], [r[key] for r in rs], "o", label=method)
            for r in rs:
                ax.annotate(f"d{r['depth']}w{r['width']}", (r["latency_ms"], r[key]), fontsize=7)
            ax.set_xlabel("decision time (ms, one observation)")
            ax.set_title(title)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return buf.getvalue()


if __name__ == "__main__":
    raise SystemExit(main())
