"""PPO with the relational-graph features extractor on CrowdCircle-v0: the shipped recipe (three
seeds), the 200k-step recipe before it (three seeds), the first 80k-step main run, the BC and
progress-shaping ablations, then curves.png, val_curves.png and results.md beside this script.

    python benchmarks/experiments/sb3/ppo_rgl.py                # train (resumes), then report
    python benchmarks/experiments/sb3/ppo_rgl.py --report-only  # redraw from the run folders

Every run is ``rgl_agent.sb3.train`` (one run folder per row under ``run_folders/``), discrete actions,
evaluated deterministically on the first 100 validation seeds. ``RECIPE`` trains 200k steps on 2
SubprocVecEnv workers with a linearly decaying learning rate and keeps the checkpoint of the best
validation average return (``--select-best``, evaluated every 10k steps); the shipped recipe
(``BATCHED_RECIPE``) is the same on 16 crowds of the batched vector env (64 steps each, the same
1,024-step rollout) for 400k steps. ``--test`` evaluates the models of both recipes, and the 80k main
run's final model, on the 500 test seeds.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import platform
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[2]
if str(ROOT) not in sys.path:  # run from any checkout without installing it
    sys.path.insert(0, str(ROOT))

import crowdnav_env  # noqa: E402
from crowdnav_env.atomic import atomic_write  # noqa: E402
from rgl_agent.sb3.train import SB3TrainConfig, train  # noqa: E402

BC_EPISODES, BC_EPOCHS, PROGRESS = 500, 20, 1.0
LONG, SHORT = 80_000, 40_000
MAIN = "bc+progress-80k"
#: the shipped recipe: MAIN's BC and shaping, 200k steps, lr 3e-4 -> 3e-5, best validation checkpoint
RECIPE = {"total_steps": 200_000, "bc_episodes": BC_EPISODES, "progress_reward": PROGRESS, "select_best": True,
          "lr_final": 3e-5, "checkpoint_every": 10_000}
RECIPE_SEEDS = (0, 1, 2)
#: training seeds of the shipped (batched) recipe: five, as the paper's methods
SHIPPED_SEEDS = (0, 1, 2, 3, 4)
#: the shipped recipe: RECIPE on 16 crowds stepped in one process (crowdnav_env.batched), 64 steps each per
#: rollout (1,024 in all, as RECIPE's 2 x 512), twice the steps: the batched env trains ~4x faster
BATCHED_RECIPE = {**RECIPE, "total_steps": 400_000, "n_envs": 16, "vec_env": "batched", "algo_kwargs": {"n_steps": 64}}

#: name -> (settings, what it shows). The main run is also evaluated at 0 steps and at SHORT steps.
RUNS = {
    MAIN: ({"total_steps": LONG, "bc_episodes": BC_EPISODES, "progress_reward": PROGRESS}, "main run"),
    "progress-only-40k": ({"total_steps": SHORT, "progress_reward": PROGRESS}, "ablation: no BC warm start"),
    "bc-only-40k": ({"total_steps": SHORT, "bc_episodes": BC_EPISODES}, "ablation: no progress shaping"),
    "bc-only-80k": ({"total_steps": LONG, "bc_episodes": BC_EPISODES}, "no progress shaping, main run's budget"),
    **{f"select-best-200k-seed{k}": ({**RECIPE, "seed": k}, f"200k recipe, seed {k}") for k in RECIPE_SEEDS},
    "select-best-200k-constant-lr": ({**RECIPE, "lr_final": None}, "200k recipe without the learning-rate decay"),
    **{f"batched16-400k-seed{k}": ({**BATCHED_RECIPE, "seed": k}, f"shipped recipe, seed {k}") for k in SHIPPED_SEEDS},
}
SUBPROC_RECIPE_RUNS = [f"select-best-200k-seed{k}" for k in RECIPE_SEEDS]
RECIPE_RUNS = [f"batched16-400k-seed{k}" for k in SHIPPED_SEEDS]  # the shipped models


def config_of(settings: dict) -> SB3TrainConfig:
    base = {"algo": "ppo", "extractor": "rgl", "seed": 0, "n_envs": 2, "vec_env": "subproc", "bc_epochs": BC_EPOCHS,
            "checkpoint_every": 20_000, "log_every": 4_096}
    return SB3TrainConfig(**{**base, **settings})


def run_main(runs_dir: Path) -> dict:
    """The main run, stopped after its checkpoints at 0 steps (BC alone) and at SHORT steps (the
    ablations' budget) to evaluate them as ``eval-<step>.json``, then resumed to LONG."""
    from stable_baselines3 import PPO

    from rgl_agent.sb3.train import evaluate_model

    config, out = config_of(RUNS[MAIN][0]), runs_dir / MAIN
    for stop in (0, SHORT):
        if (out / "model.zip").exists() or list(out.glob(f"eval-{stop}-*.json")):
            continue
        train(config, out, stop_at_step=stop)
        state = json.loads((out / "checkpoint" / "state.json").read_text())
        model = PPO.load(str(out / "checkpoint" / state["files"][0]), device="cpu")
        result = evaluate_model(model, config, crowdnav_env.benchmark_seeds("val")[: config.eval_episodes])
        result["num_timesteps"] = int(model.num_timesteps)
        atomic_write(out / f"eval-{stop}-{model.num_timesteps}.json", json.dumps(result, indent=2))
    return train(config, out)


def _rows(path: Path) -> list[dict[str, float]]:
    with open(path, newline="") as f:
        return [{k: float(v) if v != "" else math.nan for k, v in r.items()} for r in csv.DictReader(f)]


def _metrics(s: dict) -> str:
    return (f"{s['success']:.2f} | {s['collision']:.2f} | {s['timeout']:.2f} | {s['extra_time']:.2f} "
            f"| {s['avg_return']:.3f}")


def _mean_std(values: list[float]) -> str:
    """Mean ± std over training seeds, the std as crowdnav-bench's table gives it (population, ddof 0)."""
    import numpy as np

    return f"{np.mean(values):.3f} ± {np.std(values):.3f}"


def _run_rows(name: str, what: str, d: Path) -> list[str]:
    """The table rows of one run folder: its eval.json (and earlier eval-<step>-*.json, test.json)."""
    timing = json.loads((d / "timing.json").read_text())
    config = json.loads((d / "config.json").read_text())
    bc = timing.get("bc")
    bc_text = f"{bc['kept']} / {bc['transitions']}" if bc else "-"
    picked = "best val." if config.get("select_best") else "final"
    evals = [(name, what, picked, json.loads((d / "eval.json").read_text()))]
    if (d / "test.json").exists():
        evals.append((f"{name}, test", f"{picked} model on the 500 test seeds", picked,
                      {**json.loads((d / "test.json").read_text()), "num_timesteps": evals[0][3]["num_timesteps"]}))
    for p in sorted(d.glob("eval-*-*.json"), key=lambda p: -int(p.stem.split("-")[1])):
        ev = json.loads(p.read_text())
        text = "BC warm start alone" if ev["num_timesteps"] == 0 else "main run at the ablations' budget"
        evals.insert(0, (f"{name} @ {ev['num_timesteps']}", text, "checkpoint", ev))
    return [f"| {label} | {text} | {config['total_steps']} | {picked_text} @ {ev['num_timesteps']} "
            f"| {timing['steps_per_s']:.0f} | {bc_text} | {_metrics(ev['summary'])} |"
            for label, text, picked_text, ev in evals]


def report(runs_dir: Path, command: str) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    lines = [
        "# PPO + RelationalGraphExtractor on CrowdCircle-v0 (SB3-native, not the paper's method)",
        "",
        f"Command: `{command}`  ",
        (f"Machine: {platform.machine()}, {platform.python_version()}, {_cpus()} CPUs shared with other jobs; "
        f"commit {_rev()}; {time.strftime('%Y-%m-%d')}.  "),
        ("PPO (SB3 defaults except n_steps 512 per env, batch 256, ent_coef 0.01; gamma = gamma_step 0.974004), "
        "discrete 81 actions, RGL extractor (features_dim 64), 2 SubprocVecEnv workers. "
        f"BC: {BC_EPISODES} ORCA (margin 0.15 m) episodes, successes kept, {BC_EPOCHS} epochs. "
        f"Progress: potential-based, scale {PROGRESS} per metre. 200k recipe: {RECIPE['total_steps']} steps, "
        f"learning rate 3e-4 decaying linearly to {RECIPE['lr_final']}, validation every "
        f"{RECIPE['checkpoint_every']} steps, the best validation average return kept. Shipped recipe: the same "
        f"on {BATCHED_RECIPE['n_envs']} crowds of the batched vector env (n_steps "
        f"{BATCHED_RECIPE['algo_kwargs']['n_steps']} per crowd, the same 1,024-step rollout), "
        f"{BATCHED_RECIPE['total_steps']} steps. Evaluation: deterministic, first 100 val seeds, the env's own "
        "reward."),
        "",
    ]
    means = []
    for what, names in (("shipped recipe", RECIPE_RUNS), ("200k recipe", SUBPROC_RECIPE_RUNS)):
        tests = [json.loads((runs_dir / n / "test.json").read_text())["summary"] for n in names
                 if (runs_dir / n / "test.json").exists()]
        if tests:
            cells = [_mean_std([t[k] for t in tests]) for k in ("success", "collision", "timeout", "extra_time",
                                                                 "avg_return")]
            means.append(f"| {what} | {len(tests)} | " + " | ".join(cells) + " |")
    if means:
        lines += ["The recipes on the 500 test seeds (mean ± std over training seeds):", "",
                  "| recipe | seeds | success | collision | timeout | extra time (s) | avg. return |",
                  "|---|---|---|---|---|---|---|", *means, ""]
    lines += [
        ("Per run: the first 100 validation seeds, or the 500 test seeds in the rows marked test; trained steps "
         "as requested (PPO runs whole rollouts of 1,024 steps)."),
        "",
        ("| run | what | trained steps | model @ env steps | train steps/s | BC kept / transitions | success "
         "| collision | timeout | extra time (s) | avg. return |"),
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, (_, what) in RUNS.items():
        d = runs_dir / name
        if not (d / "eval.json").exists():
            lines.append(f"| {name} | {what} | not run | | | | | | | | |")
            continue
        lines += _run_rows(name, what, d)
        rows = _rows(d / "progress.csv")
        x = [r["timesteps"] for r in rows]
        ax1.plot(x, [r["success_rate"] for r in rows], label=name, lw=1)
        ax2.plot(x, [r["ep_rew_mean"] for r in rows], label=name, lw=1)
    ax1.set(xlabel="env steps", ylabel="success rate (last 100 training episodes)", ylim=(0, 1))
    ax2.set(xlabel="env steps", ylabel="episode return, env reward (last 100)")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
        _k_steps(ax)
    ax1.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(HERE / "curves.png", dpi=110)
    plt.close(fig)
    _val_curves(runs_dir, plt)
    lines += ["", "![learning curves](curves.png)", "",
              ("Training curves are the stochastic policy on training episodes (SB3 Monitor, unshaped reward); "
              "the table is the deterministic model on validation seeds."), "",
              "![validation curves](val_curves.png)", "",
              ("Validation curves (`val.csv` of the `--select-best` runs): the deterministic policy on the first 100 "
               "validation seeds at every checkpoint; the marker is the kept (best average return) checkpoint; dotted: "
               "the targets (success 0.90, collision 0.05). At step 0 (BC alone) collision is 0.52 to 0.71, off "
               "the chart."), ""]
    return "\n".join(lines)


def _k_steps(ax) -> None:
    from matplotlib.ticker import FuncFormatter

    ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v / 1000:.0f}k"))


def _val_curves(runs_dir: Path, plt) -> None:
    """val_curves.png: validation success and collision against env steps of the select-best runs."""
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    for name, (settings, _) in RUNS.items():
        path = runs_dir / name / "val.csv"
        if not settings.get("select_best") or not path.exists():
            continue
        rows = _rows(path)
        x = [r["timesteps"] for r in rows]
        best = [r for r in rows if r["best"] == 1][-1]
        for ax, key in ((ax1, "success"), (ax2, "collision")):
            (line,) = ax.plot(x, [r[key] for r in rows], label=name, lw=1)
            ax.plot([best["timesteps"]], [best[key]], "o", color=line.get_color())
    ax1.set(xlabel="env steps", ylabel="validation success (100 seeds)", ylim=(0, 1))
    # the BC start (0.5 to 0.7 collision) is off the chart: the range near the 0.05 target is what matters
    ax2.set(xlabel="env steps", ylabel="validation collision (100 seeds)", ylim=(0, 0.3))
    for ax in (ax1, ax2):
        ax.axhline(0.90 if ax is ax1 else 0.05, color="grey", ls=":", lw=1)
        ax.grid(alpha=0.3)
        _k_steps(ax)
    ax1.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(HERE / "val_curves.png", dpi=110)
    plt.close(fig)


def _rev() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=HERE, capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _cpus() -> int:
    import os

    return os.cpu_count() or 1


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs-dir", type=Path, default=HERE / "run_folders")
    ap.add_argument("--only", nargs="*", choices=list(RUNS), default=None, help="train only these rows")
    ap.add_argument("--report-only", action="store_true")
    ap.add_argument("--test", action="store_true", help="also evaluate the main run's model on the 500 test seeds")
    args = ap.parse_args(argv)
    if not args.report_only:
        for name in args.only or list(RUNS):
            t0 = time.perf_counter()
            result = run_main(args.runs_dir) if name == MAIN else train(config_of(RUNS[name][0]), args.runs_dir / name)
            s = result["summary"]
            print(f"{name}: success {s['success']:.2f} collision {s['collision']:.2f} "
                  f"({time.perf_counter() - t0:.0f} s)", flush=True)
    if args.test:
        from rgl_agent.sb3 import load_sb3_policy
        from rgl_agent.sb3.train import evaluate_model

        for name in [MAIN, *SUBPROC_RECIPE_RUNS, *RECIPE_RUNS]:  # each model meets the test seeds once
            out, config = args.runs_dir / name, config_of(RUNS[name][0])
            if (out / "test.json").exists():
                continue
            model = load_sb3_policy(out / ("best.zip" if config.select_best else "model.zip")).model
            result = evaluate_model(model, config, crowdnav_env.benchmark_seeds("test"))
            result["split"] = "test"
            atomic_write(out / "test.json", json.dumps(result, indent=2))
    # the rows come from one command (each row resumes or is skipped when done), however often it was called
    command = "python benchmarks/experiments/sb3/ppo_rgl.py --test"
    atomic_write(HERE / "results.md", report(args.runs_dir, command))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
