"""Train a policy from Python on a short schedule, then test it beside the shipped checkpoint.

    python examples/train_short.py [--method rgl-linear] [--seed 0] [--out runs/example-rgl-linear]
                                   [--il-episodes 500] [--il-epochs 20] [--rl-episodes 300]
                                   [--val-episodes 100] [--test-episodes 100] [--overwrite]

The defaults are far shorter than the paper's schedule (2000 IL demonstrations, 50 IL epochs,
10000 RL episodes; ``crowdnav-train``'s defaults), so expect a weaker policy than the shipped
one. Measured with the defaults (rgl-linear, seed 0; 12 minutes wall-clock on 2 cores with three
training runs beside it): success 0.97, collision 0.02, extra time 3.84 s, average return 0.552
on the first 100 test seeds, against the shipped seed 0's 0.98 / 0.00 / 2.58 s / 0.596. The RL
exploration (epsilon 0.5 -> 0.1), the target-network copy and validation are spread over the
short RL phase by the same proportions as the paper's (decay over 40 % of RL, a copy every 10 %,
validation every 20 %).

The run folder holds ``config.json``, CSV logs (``il.csv``, ``episodes.csv``, ``val.csv``), the
resumable ``last.pt`` and the best-validation policy ``best.safetensors``. Interrupt the script
and run it again with the same arguments: it resumes from ``last.pt``. Other arguments on the
same folder are refused unless ``--overwrite``.

RL episodes are collected by a worker process, so the entry point is guarded by
``if __name__ == "__main__":``, as any script that trains must be.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import crowdnav_env
import rgl_agent
from rgl_agent.evaluation import evaluate
from rgl_agent.training import METHODS, RunFolderError, TrainConfig, Trainer


def short_config(method: str, seed: int, il_episodes: int, il_epochs: int, rl_episodes: int,
                 val_episodes: int = 100) -> TrainConfig:
    """The paper's settings with the schedule shortened. The RL milestones keep the paper's
    proportions of the RL phase: epsilon decays over 40 % of it (paper: 4000 of 10000 episodes),
    the target network is copied every 10 % (paper: 1000); validation runs every 20 %."""
    frac = lambda f: max(1, round(f * rl_episodes))  # noqa: E731
    return TrainConfig(method=method, seed=seed, il_episodes=il_episodes, il_epochs=il_epochs,
                       rl_episodes=rl_episodes, epsilon_decay_episodes=frac(0.4),
                       target_update_interval=frac(0.1), val_interval=frac(0.2),
                       val_episodes=val_episodes)


def report(name: str, policy, episodes: int) -> str:
    s = evaluate(policy, crowdnav_env.benchmark_seeds("test")[:episodes]).summary
    return (f"{name:36s} success {s['success']:.3f}  collision {s['collision']:.3f}  "
            f"extra time {s['extra_time']:.2f} s  avg. return {s['avg_return']:.3f}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--method", default="rgl-linear", choices=list(METHODS))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=None, help="run folder (default runs/example-METHOD)")
    p.add_argument("--il-episodes", type=int, default=500, help="ORCA demonstrations (paper: 2000)")
    p.add_argument("--il-epochs", type=int, default=20, help="passes over the demonstrations (paper: 50)")
    p.add_argument("--rl-episodes", type=int, default=300, help="RL episodes (paper: 10000)")
    p.add_argument("--val-episodes", type=int, default=100, help="validation seeds per validation (paper: 100)")
    p.add_argument("--test-episodes", type=int, default=100, help="first test seeds to evaluate on (1 to 500)")
    p.add_argument("--overwrite", action="store_true", help="replace a run with other settings in --out")
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    if not 1 <= a.test_episodes <= 500:
        p.error(f"--test-episodes must be in 1..500 (the benchmark has 500 test seeds), got {a.test_episodes}")
    out = a.out if a.out is not None else Path("runs") / f"example-{a.method}"
    try:
        config = short_config(a.method, a.seed, a.il_episodes, a.il_epochs, a.rl_episodes, a.val_episodes)
        trainer = Trainer(config, out, overwrite=a.overwrite, progress=not a.no_progress)
    except (ValueError, RunFolderError) as e:  # both name the bad setting or folder
        p.error(str(e))

    trainer.learn()
    print(f"run folder {out}: best validation average return {trainer.state.best_val:.3f} "
          f"at RL episode {trainer.state.best_episode}")

    trained = rgl_agent.load_policy(out / "best.safetensors")
    print(f"first {a.test_episodes} test seeds:")
    print("  " + report(f"{a.method} (this run)", trained, a.test_episodes))
    if a.method in rgl_agent.pretrained.available():
        shipped = rgl_agent.load_pretrained(a.method, seed=0)
        print("  " + report(f"{a.method} (shipped, seed 0)", shipped, a.test_episodes))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
