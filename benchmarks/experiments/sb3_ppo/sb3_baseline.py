"""An extra baseline, labelled as such: SB3 PPO or DQN trained on CrowdCircle-v0 through a plain
SB3 pipeline (``make_vec_env``, ``MultiInputPolicy``, ``Monitor``), then evaluated by the same
runner as the table. It also shows the env working in a real SB3 pipeline.

    python benchmarks/experiments/sb3_ppo/sb3_baseline.py --algo ppo --timesteps 200000 --seed 0

Writes ``model.zip`` (SB3's own format: load it only from a source you trust, it unpickles),
``sb3.md`` and ``sb3.json`` under ``--out``, each atomically (default: this script's folder,
``benchmarks/experiments/sb3_ppo``, for PPO; ``benchmarks/experiments/sb3_dqn`` beside it for DQN).
"""

from __future__ import annotations

import functools
import json
import sys
import time
from pathlib import Path
from typing import Any

import crowdnav_env
from crowdnav_env.atomic import atomic_path, atomic_write
from crowdnav_env.config import CrowdNavConfig
from rgl_agent.cli_common import ArgumentParser, int_at_least, run, writable_dir
from rgl_agent.evaluation import PolicySpec, evaluate_specs
from rgl_agent.evaluation.provenance import git_rev, machine_line
from rgl_agent.evaluation.table import aggregate

HERE = Path(__file__).resolve().parent
PROG = "python benchmarks/experiments/sb3_ppo/sb3_baseline.py"
ALGOS = ("ppo", "dqn")


def _algo_class(name: str):
    from stable_baselines3 import DQN, PPO

    return {"ppo": PPO, "dqn": DQN}[name]


def load_sb3(algo: str, path: str, env) -> Any:
    """Runner factory: the trained SB3 model (its ``predict`` is SB3's)."""
    return _algo_class(algo).load(path, device="cpu")


def train(algo: str, timesteps: int, seed: int, out: Path, n_envs: int) -> Path:
    import torch
    from stable_baselines3.common.env_util import make_vec_env

    torch.set_num_threads(1)
    env = make_vec_env("crowdnav_env:CrowdCircle-v0", n_envs=n_envs if algo == "ppo" else 1, seed=seed)
    kwargs: dict[str, Any] = {"gamma": CrowdNavConfig().gamma_step, "seed": seed, "device": "cpu", "verbose": 0}
    if algo == "ppo":
        kwargs.update(n_steps=512, batch_size=256, ent_coef=0.01)
    else:
        kwargs.update(learning_starts=5000, exploration_fraction=0.3, buffer_size=100_000)
    model = _algo_class(algo)("MultiInputPolicy", env, **kwargs)
    model.learn(total_timesteps=timesteps, progress_bar=False)
    path = out / "model.zip"
    with atomic_path(path) as tmp:
        model.save(tmp)
    return path


def _body(argv: list[str] | None) -> int:
    ap = ArgumentParser(prog=PROG, description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--algo", choices=ALGOS, default="ppo")
    ap.add_argument("--timesteps", type=int_at_least(1), default=200_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--n-envs", type=int_at_least(1), default=8)
    ap.add_argument("--episodes", type=int_at_least(1), default=500)
    ap.add_argument("--workers", type=int_at_least(1), default=None)
    ap.add_argument("--out", type=Path, default=None,
                    help=f"output folder (default: {HERE.parent}/sb3_ALGO, i.e. this folder for ppo)")
    args = ap.parse_args(argv)
    out = writable_dir(args.out if args.out is not None else HERE.parent / f"sb3_{args.algo}")
    t0 = time.perf_counter()
    path = train(args.algo, args.timesteps, args.seed, out, args.n_envs)
    train_s = time.perf_counter() - t0
    seeds = crowdnav_env.benchmark_seeds("test")[: args.episodes]
    label = f"sb3-{args.algo} (extra baseline)"
    spec = PolicySpec(label, label=label, train_seed=args.seed,
                      factory=functools.partial(load_sb3, args.algo, str(path)))
    records = evaluate_specs([spec], {}, seeds, workers=args.workers)[0].records
    summary = aggregate(records, CrowdNavConfig())[label]
    m = summary["mean"]
    command = f"{PROG} " + " ".join(sys.argv[1:] if argv is None else argv)
    text = "\n".join([
        f"# Extra baseline: SB3 {args.algo.upper()} on CrowdCircle-v0 (not in the paper)",
        "",
        f"Command: `{command}`  ",
        f"Machine: {machine_line()}; commit {_script_rev()}; training {train_s:.0f} s for {args.timesteps} env steps; "
        f"{time.strftime('%Y-%m-%d')}.",
        f"Default SB3 `MultiInputPolicy`, discrete actions, gamma = gamma_step = {CrowdNavConfig().gamma_step:.6f}; "
        f"evaluated on {len(seeds)} test seeds.",
        "",
        "| method | success | collision | timeout | extra time (s) | avg. return | max diff |",
        "|---|---|---|---|---|---|---|",
        f"| {label} | {m['success']:.3f} | {m['collision']:.3f} | {m['timeout']:.3f} | {m['extra_time']:.2f} | "
        f"{m['avg_return']:.3f} | {m['max_diff']:.3f} |",
    ]) + "\n"
    atomic_write(out / "sb3.json", json.dumps({"command": command, "train_s": train_s, "summary": summary}, indent=2))
    atomic_write(out / "sb3.md", text)
    print(text)
    return 0


def main(argv: list[str] | None = None) -> int:
    return run(PROG, _body, argv)


def _script_rev() -> str:
    """The commit of the checkout this script is in (not of the current folder)."""
    return git_rev(HERE)


if __name__ == "__main__":
    raise SystemExit(main())
