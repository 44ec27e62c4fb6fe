"""Reporting for training runs: test-set evaluation, learning curves, shipping checkpoints.

    python -m rgl_agent.training.report evaluate POLICY.safetensors|orca [--margin M] --out result.json
    python -m rgl_agent.training.report plot RUN_DIR --out curves.png
    python -m rgl_agent.training.report ship RUN_DIR --dest rgl_agent/pretrained [--test result.json] [--note TEXT]
        [--variant specialist|generalist|unicycle-generalist]
    python -m rgl_agent.training.report copy-logs RUN_DIR --dest LOG_DIR

``ship`` copies the run's best-validation policy to ``DEST/<method>-seed<k>.safetensors``
with ``<method>-seed<k>.json``: the full TrainConfig, the schedule actually run (episodes done,
whether it was stopped early by a wall-clock budget), wall times, validation and test metrics.
With ``--variant`` other than ``specialist`` the files are ``<method>-<variant>-seed<k>.*``
(:func:`rgl_agent.pretrained.checkpoint_stem`). ``copy-logs`` copies a run's CSV logs, config and
timing (:data:`RUN_LOGS`) into a folder, each file atomically.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from crowdnav_env.atomic import atomic_write

from ..pretrained import VARIANTS, checkpoint_stem

__all__ = ["evaluate_file", "plot_run", "ship_run", "copy_logs", "RUN_LOGS", "main"]

#: The files of a run folder kept beside a shipped checkpoint (columns: docs/training.md).
RUN_LOGS = ("episodes.csv", "il.csv", "val.csv", "config.json", "timing.json")


def _rows(path: Path) -> list[dict[str, str]]:
    if not path.is_file():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def evaluate_file(policy: str, split: str = "test", margin: float = 0.0, workers: int | None = None) -> dict[str, Any]:
    """Test-set (or validation-set) metrics of a policy file or ``"orca"`` (safety ``margin`` in m),
    computed by :func:`rgl_agent.evaluation.evaluate` in the policy's own env settings."""
    from crowdnav_env import benchmark_seeds

    from ..evaluation import PolicySpec, evaluate
    from ..policies import load_policy

    if policy == "orca":
        from crowdnav_env import CrowdNavConfig

        spec = PolicySpec("orca", policy_kwargs={"safety_margin": margin})
        env = {**CrowdNavConfig().to_dict(), "action_type": "continuous"}
        extra: dict[str, Any] = {"safety_margin": margin}
    else:
        loaded = load_policy(policy)
        spec = PolicySpec(loaded.method, checkpoint=policy)
        env = {**loaded.config.to_dict(), "action_type": "discrete"}
        extra = {"planning": {"depth": loaded.planner.depth, "width": loaded.planner.width,
                              "mask_terminal": loaded.planner.mask_terminal}}
    seeds = benchmark_seeds(split)
    t0 = time.perf_counter()
    summary = evaluate(spec, seeds, env, workers=workers).summary
    return {"method": spec.method, "policy": policy, "split": split, "episodes": len(seeds),
            "wall_s": time.perf_counter() - t0, **summary, **extra}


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
    atomic_write(out, lambda f: fig.savefig(f, format="png", dpi=90))
    plt.close(fig)


def copy_logs(run_dir: Path, dest: Path) -> list[Path]:
    """Copy the :data:`RUN_LOGS` files of ``run_dir`` into ``dest`` (created), each atomically;
    a missing one -> FileNotFoundError naming it. Returns the written paths."""
    run_dir, dest = Path(run_dir), Path(dest)
    missing = [f for f in RUN_LOGS if not (run_dir / f).is_file()]
    if missing:
        raise FileNotFoundError(f"{run_dir} lacks {missing}: is it a finished crowdnav-train run folder?")
    dest.mkdir(parents=True, exist_ok=True)
    for f in RUN_LOGS:
        atomic_write(dest / f, (run_dir / f).read_bytes())
    return [dest / f for f in RUN_LOGS]


def ship_run(run_dir: Path, test: Path | None, note: str, dest: Path, variant: str = "specialist") -> Path:
    """Copy ``run_dir``'s best-validation policy into ``dest`` as the shipped file of ``variant``
    (``<method>-seed<k>.safetensors``, or ``<method>-<variant>-seed<k>.safetensors``) with its
    ``.json`` record (see the module docstring)."""
    from .config import TrainConfig

    run_dir = Path(run_dir)
    cfg = TrainConfig.load(run_dir / "config.json")
    dest = Path(dest)
    name = checkpoint_stem(cfg.method, cfg.seed, variant)  # validates the variant before any file is written
    timing = json.loads((run_dir / "timing.json").read_text()) if (run_dir / "timing.json").is_file() else {}
    val = _rows(run_dir / "val.csv")
    best = [r for r in val if r["best"] == "1"]
    rl_done = int(timing.get("rl_episodes", 0))
    il_rows = [r for r in _rows(run_dir / "episodes.csv") if r["phase"] == "il"]
    il_events = {e: sum(r["event"] == e for r in il_rows) for e in ("success", "collision", "timeout")}
    meta = {
        "method": cfg.method,
        "seed": cfg.seed,
        "variant": variant,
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
    atomic_write(dest / f"{name}.safetensors", (run_dir / "best.safetensors").read_bytes())
    atomic_write(dest / f"{name}.json", json.dumps(meta, indent=2) + "\n")
    return dest / f"{name}.safetensors"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m rgl_agent.training.report")
    sub = p.add_subparsers(dest="cmd", required=True)
    e = sub.add_parser("evaluate", help="test-set metrics of a policy file (or orca) as JSON")
    e.add_argument("policy", help="a policy file saved by policy.save (e.g. a run's best.safetensors), or orca")
    e.add_argument("--split", default="test", choices=["test", "val"], help="seed split (default test)")
    e.add_argument("--margin", type=float, default=0.0, help="ORCA's safety margin in m (default 0)")
    e.add_argument("--workers", type=int, default=None, help="worker processes (default: all cores)")
    e.add_argument("--out", required=True, help="JSON file to write")
    pl = sub.add_parser("plot", help="learning curves of a run folder as PNG")
    pl.add_argument("run_dir", help="a crowdnav-train run folder")
    pl.add_argument("--out", required=True, help="PNG file to write")
    pl.add_argument("--title", default=None, help="figure title (default: method and seed)")
    s = sub.add_parser("ship", help="copy a run's best checkpoint and its record into a pretrained folder")
    s.add_argument("run_dir", help="a finished crowdnav-train run folder")
    s.add_argument("--dest", required=True, help="folder to ship into (the repo's rgl_agent/pretrained to release it)")
    s.add_argument("--test", default=None, help="the run's test result JSON (from evaluate) to include")
    s.add_argument("--note", default="", help="free text kept in the record")
    s.add_argument("--variant", default="specialist", choices=VARIANTS,
                   help="what the run was trained on; names the shipped files (default specialist: <method>-seed<k>)")
    c = sub.add_parser("copy-logs", help="copy a run's CSV logs, config and timing into a folder")
    c.add_argument("run_dir", help="a finished crowdnav-train run folder")
    c.add_argument("--dest", required=True, help="folder to copy them into (created)")
    a = p.parse_args(argv)
    if a.cmd == "evaluate":
        r = evaluate_file(a.policy, a.split, a.margin, a.workers)
        atomic_write(a.out, json.dumps(r, indent=2) + "\n")
        print(json.dumps({k: r[k] for k in ("method", "success", "collision", "timeout", "extra_time", "avg_return",
                                            "max_diff", "wall_s")}))
    elif a.cmd == "plot":
        plot_run(Path(a.run_dir), Path(a.out), a.title)
    elif a.cmd == "copy-logs":
        copy_logs(Path(a.run_dir), Path(a.dest))
    else:
        print(ship_run(Path(a.run_dir), None if a.test is None else Path(a.test), a.note, Path(a.dest), a.variant))
    return 0


if __name__ == "__main__":
    sys.exit(main())
