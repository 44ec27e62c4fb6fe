"""Reporting for training runs: test-set evaluation, learning curves, shipping checkpoints.

    python -m rgl_agent.training.report evaluate POLICY.safetensors|orca [--margin M] --out result.json
    python -m rgl_agent.training.report plot RUN_DIR --out curves.png
    python -m rgl_agent.training.report ship RUN_DIR [--test result.json] [--note TEXT]

``ship`` copies the run's best-validation policy to ``rgl_agent/pretrained/<method>-seed<k>.safetensors``
with ``<method>-seed<k>.json``: the full TrainConfig, the schedule actually run (episodes done,
whether it was stopped early by a wall-clock budget), wall times, validation and test metrics.
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["evaluate_file", "plot_run", "ship_run", "main"]


def _rows(path: Path) -> list[dict[str, str]]:
    if not path.is_file():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def evaluate_file(policy_path: str, split: str = "test", margin: float = 0.0, num_envs: int = 100) -> dict[str, Any]:
    import torch
    from crowdnav_env import CrowdNavConfig, benchmark_seeds

    from .rollout import evaluate

    torch.set_num_threads(1)
    if policy_path == "orca":
        from crowdnav_env.observation import observation_slots, observation_space

        from crowdnav_env.gym_env import make_action_space

        from ..policies import ORCAPolicy

        cfg = CrowdNavConfig(action_type="continuous")
        policy = ORCAPolicy(observation_space(cfg, observation_slots(cfg.human_num, 1)), make_action_space(cfg),
                            config=cfg, safety_margin=margin)
        method = "orca"
    else:
        from ..policies import load_policy

        policy = load_policy(policy_path)
        cfg = policy.config
        method = policy.method
    seeds = benchmark_seeds(split)
    t0 = time.perf_counter()
    summary, _ = evaluate(policy, seeds, cfg, num_envs=num_envs)
    out = {"method": method, "policy": policy_path, "split": split, "episodes": len(seeds),
           "wall_s": time.perf_counter() - t0, **summary}
    if method == "orca":
        out["safety_margin"] = margin
    else:
        out["planning"] = {"depth": policy.planner.depth, "width": policy.planner.width,
                           "mask_terminal": policy.planner.mask_terminal}
    return out


def plot_run(run_dir: Path, out: Path, title: str | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dir = Path(run_dir)
    cfg = json.loads((run_dir / "config.json").read_text())
    il = _rows(run_dir / "il.csv")
    eps = [r for r in _rows(run_dir / "episodes.csv") if r["phase"] == "rl"]
    val = _rows(run_dir / "val.csv")
    fig, ax = plt.subplots(2, 2, figsize=(11, 7.5))
    if il:
        ax[0, 0].plot([int(r["epoch"]) for r in il], [float(r["value_loss"]) for r in il], label="value MSE")
        if any(float(r["motion_loss"] or 0) > 0 for r in il):
            ax[0, 0].plot([int(r["epoch"]) for r in il], [float(r["motion_loss"]) for r in il], label="motion MSE")
        ax[0, 0].set_yscale("log")
        ax[0, 0].legend()
    ax[0, 0].set_title("imitation learning (per epoch)")
    ax[0, 0].set_xlabel("IL epoch")
    if eps:
        x = np.array([int(r["episode"]) for r in eps])
        w = max(1, min(100, len(eps) // 10))
        k = np.ones(w) / w

        def roll(v):
            return np.convolve(np.asarray(v, float), k, mode="valid")

        xs = x[w - 1 :]
        ax[0, 1].plot(xs, roll([r["event"] == "success" for r in eps]), label="success")
        ax[0, 1].plot(xs, roll([r["event"] == "collision" for r in eps]), label="collision")
        ax[0, 1].plot(xs, roll([r["event"] == "timeout" for r in eps]), label="timeout")
        ax[0, 1].plot(x, [float(r["epsilon"]) for r in eps], "k--", lw=1, label="epsilon")
        ax[0, 1].set_ylim(0, 1)
        ax[0, 1].legend(fontsize=8)
        vl = [float(r["value_loss"]) if r["value_loss"] else np.nan for r in eps]
        ax[1, 0].plot(xs, roll(vl), label="value TD MSE")
        ml = [float(r["motion_loss"]) if r["motion_loss"] else np.nan for r in eps]
        if np.nanmax(ml) > 0:
            ax[1, 0].plot(xs, roll(ml), label="motion MSE")
        ax[1, 0].set_yscale("log")
        ax[1, 0].legend()
    ax[0, 1].set_title(f"training episodes (rolling mean of {w if eps else 0}; with exploration)")
    ax[0, 1].set_xlabel("RL episode")
    ax[1, 0].set_title("RL losses (mean of the episode's minibatches)")
    ax[1, 0].set_xlabel("RL episode")
    if val:
        vx = [int(r["rl_episode"]) for r in val]
        ax[1, 1].plot(vx, [float(r["success"]) for r in val], "o-", label="success")
        ax[1, 1].plot(vx, [float(r["collision"]) for r in val], "o-", label="collision")
        ax[1, 1].plot(vx, [float(r["avg_return"]) for r in val], "s-", label="avg. return")
        ax[1, 1].legend(fontsize=8)
    ax[1, 1].set_title(f"validation ({cfg['val_episodes']} seeds, greedy)")
    ax[1, 1].set_xlabel("RL episode (0 = after IL)")
    fig.suptitle(title or f"{cfg['method']} seed {cfg['seed']}")
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    plt.close(fig)


def ship_run(run_dir: Path, test: Path | None = None, note: str = "", dest: Path | None = None) -> Path:
    from .config import TrainConfig

    run_dir = Path(run_dir)
    cfg = TrainConfig.load(run_dir / "config.json")
    dest = Path(dest) if dest is not None else Path(__file__).resolve().parent.parent / "pretrained"
    name = f"{cfg.method}-seed{cfg.seed}"
    timing = json.loads((run_dir / "timing.json").read_text()) if (run_dir / "timing.json").is_file() else {}
    val = _rows(run_dir / "val.csv")
    best = [r for r in val if r["best"] == "1"]
    rl_done = int(timing.get("rl_episodes", 0))
    il_rows = [r for r in _rows(run_dir / "episodes.csv") if r["phase"] == "il"]
    il_events = {e: sum(r["event"] == e for r in il_rows) for e in ("success", "collision", "timeout")}
    meta = {
        "method": cfg.method,
        "seed": cfg.seed,
        "checkpoint": "best validation average return",
        "best_val": best[-1] if best else None,
        "schedule_run": {
            "il_episodes": int(timing.get("il_episodes", 0)),
            "il_kept": il_events["success"] + il_events["collision"],
            "il_demo_outcomes": il_events,
            "il_epochs": cfg.il_epochs,
            "il_updates": int(timing.get("il_updates", 0)),
            "rl_episodes_done": rl_done,
            "rl_episodes_planned": cfg.rl_episodes,
            "rl_updates": int(timing.get("rl_updates", 0)),
            "stopped_early_by_wall_clock_budget": rl_done < cfg.rl_episodes,
            "paper_schedule": "2000 IL episodes + 10000 RL episodes (this is a REDUCED schedule)"
            if rl_done < 10000 or cfg.il_episodes < 2000 else "paper schedule",
        },
        "timing": timing,
        "train_config": cfg.to_dict(),
        "validation_history": val,
        "note": note,
    }
    if test is not None:
        meta["test"] = json.loads(Path(test).read_text())
    shutil.copyfile(run_dir / "best.safetensors", dest / f"{name}.safetensors")
    (dest / f"{name}.json").write_text(json.dumps(meta, indent=2) + "\n")
    return dest / f"{name}.safetensors"


PAPER_TABLE1 = {  # REFERENCE section 5: circle crossing, 5 humans, invisible robot, 500 test cases
    "orca": ("0.43", "0.57", "2.93", "0.081", "0.604"),
    "lm-sarl-linear": ("0.90 +- 0.02", "0.09 +- 0.02", "3.15 +- 0.24", "0.506 +- 0.018", "0.179"),
    "rgl-linear": ("0.92 +- 0.02", "0.04 +- 0.03", "2.35 +- 0.13", "0.541 +- 0.014", "0.144"),
    "mp-rgl-onestep": ("0.93 +- 0.02", "0.03 +- 0.02", "2.15 +- 0.13", "0.551 +- 0.025", "0.134"),
    "mp-rgl-multistep": ("0.96 +- 0.02", "0.02 +- 0.01", "1.86 +- 0.07", "0.591 +- 0.009", "0.094"),
}


def table(results: list[Path]) -> str:
    """Markdown rows: measured (this repo) beside the paper's Table 1, one row per result JSON."""
    lines = ["| method | source | Success | Collision | Timeout | Extra Time (s) | Avg. Return | Max Diff. | discomfort /s |",
             "|---|---|---|---|---|---|---|---|---|"]
    for p in results:
        r = json.loads(Path(p).read_text())
        m = r["method"]
        label = m + (f" (margin {r['safety_margin']})" if m == "orca" else "")
        if m in PAPER_TABLE1 and not (m == "orca" and r.get("safety_margin", 0) != 0):
            ps = PAPER_TABLE1[m]
            lines.append(f"| {label} | paper | {ps[0]} | {ps[1]} | | {ps[2]} | {ps[3]} | {ps[4]} | |")
        lines.append(f"| {label} | measured | {r['success']:.3f} | {r['collision']:.3f} | {r['timeout']:.3f} | "
                     f"{r['extra_time']:.2f} | {r['avg_return']:.3f} | {r['max_diff']:.3f} | {r['discomfort_per_s']:.3f} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m rgl_agent.training.report")
    sub = p.add_subparsers(dest="cmd", required=True)
    e = sub.add_parser("evaluate")
    e.add_argument("policy")
    e.add_argument("--split", default="test")
    e.add_argument("--margin", type=float, default=0.0)
    e.add_argument("--num-envs", type=int, default=100)
    e.add_argument("--out", required=True)
    pl = sub.add_parser("plot")
    pl.add_argument("run_dir")
    pl.add_argument("--out", required=True)
    pl.add_argument("--title", default=None)
    s = sub.add_parser("ship")
    s.add_argument("run_dir")
    s.add_argument("--test", default=None)
    s.add_argument("--note", default="")
    tb = sub.add_parser("table")
    tb.add_argument("results", nargs="+")
    a = p.parse_args(argv)
    if a.cmd == "table":
        print(table([Path(x) for x in a.results]), end="")
        return 0
    if a.cmd == "evaluate":
        r = evaluate_file(a.policy, a.split, a.margin, a.num_envs)
        Path(a.out).write_text(json.dumps(r, indent=2) + "\n")
        print(json.dumps({k: r[k] for k in ("method", "success", "collision", "timeout", "extra_time", "avg_return", "max_diff", "wall_s")}))
    elif a.cmd == "plot":
        plot_run(Path(a.run_dir), Path(a.out), a.title)
    else:
        print(ship_run(Path(a.run_dir), None if a.test is None else Path(a.test), a.note))
    return 0


if __name__ == "__main__":
    sys.exit(main())
