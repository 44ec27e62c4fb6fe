"""Where PPO-RGL's training time goes: env steps per second of the training VecEnv alone, of the
same VecEnv driven by the RGL policy (rollouts, no updates), and of PPO learning (rollouts and
updates), measured in one process so that their ratios hold on a loaded machine.

    python benchmarks/experiments/sb3/throughput.py [--steps 8192] [--repeats 2]

Every phase uses the 200k recipe's configuration (``ppo_rgl.RECIPE``: 2 SubprocVecEnv workers,
progress shaping, discrete actions, PPO's n_steps 512 per env) and ``rgl_agent.sb3.train``'s own
VecEnv (``make_vec``) and model construction. Phases run interleaved ``--repeats`` times; the best
of each is kept. Writes ``throughput.json`` and ``throughput.md`` beside this script.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[2]
if str(ROOT) not in sys.path:  # run from any checkout without installing it
    sys.path.insert(0, str(ROOT))
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import numpy as np  # noqa: E402
from ppo_rgl import RECIPE, _cpus, _rev, config_of  # noqa: E402

from crowdnav_env.atomic import atomic_write  # noqa: E402
from rgl_agent.sb3.train import algo_kwargs, derived_seed, learning_rate, make_vec, policy_kwargs  # noqa: E402

PHASES = ("env alone (random actions)", "rollouts with the RGL policy", "PPO learning (rollouts + updates)")


def _env_alone(venv, steps: int, rng: np.random.Generator) -> float:
    """Steps/s of the VecEnv under uniformly random actions (all envs step together)."""
    venv.reset()
    n = venv.num_envs
    t0 = time.perf_counter()
    for _ in range(steps // n):
        venv.step(rng.integers(0, venv.action_space.n, size=n))
    return (steps // n) * n / (time.perf_counter() - t0)


def _rollouts(model, venv, steps: int) -> float:
    """Steps/s of the VecEnv with the policy choosing (stochastic, as in PPO's rollouts)."""
    import torch

    obs = venv.reset()
    n = venv.num_envs
    t0 = time.perf_counter()
    with torch.no_grad():
        for _ in range(steps // n):
            actions, _ = model.predict(obs, deterministic=False)
            obs, _, _, _ = venv.step(actions)
    return (steps // n) * n / (time.perf_counter() - t0)


def _learning(model, steps: int) -> float:
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps, reset_num_timesteps=False, progress_bar=False)
    return steps / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> int:
    import torch
    from stable_baselines3 import PPO

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=8192, help="env steps per phase and repeat (a multiple of 1024)")
    ap.add_argument("--repeats", type=int, default=2, help="interleaved repeats; the best of each phase is kept")
    args = ap.parse_args(argv)
    if args.steps < 1024 or args.steps % 1024:
        raise SystemExit(f"throughput.py: --steps must be a positive multiple of 1024 (one PPO rollout), "
                         f"got {args.steps}")
    if args.repeats < 1:
        raise SystemExit(f"throughput.py: --repeats must be >= 1, got {args.repeats}")
    torch.set_num_threads(1)  # as rgl_agent.sb3.train does
    config = config_of({**RECIPE, "seed": 0})
    rng = np.random.default_rng(0)
    venv = make_vec(config, derived_seed(0, 0, 0))
    model = PPO("MultiInputPolicy", venv, seed=0, device="cpu", verbose=0, policy_kwargs=policy_kwargs(config),
                **{**algo_kwargs(config), "learning_rate": learning_rate(config)})
    best = dict.fromkeys(PHASES, 0.0)
    for _ in range(args.repeats):
        for phase, rate in zip(PHASES, (lambda: _env_alone(venv, args.steps, rng),
                                        lambda: _rollouts(model, venv, args.steps),
                                        lambda: _learning(model, args.steps))):
            best[phase] = max(best[phase], rate())
    venv.close()
    alone = best[PHASES[0]]
    command = "python benchmarks/experiments/sb3/throughput.py " + " ".join(argv if argv is not None else sys.argv[1:])
    record = {"command": command.strip(), "machine": f"{platform.machine()}, {_cpus()} CPUs shared with other jobs",
              "commit": _rev(), "date": time.strftime("%Y-%m-%d"), "steps": args.steps, "repeats": args.repeats,
              "n_envs": config.n_envs, "vec_env": config.vec_env, "steps_per_s": best}
    atomic_write(HERE / "throughput.json", json.dumps(record, indent=2) + "\n")
    lines = ["# PPO-RGL training throughput: where the time goes", "",
             f"Command: `{record['command']}`  ",
             f"Machine: {record['machine']}; commit {record['commit']}; {record['date']}.  ",
             (f"One process, {config.n_envs} {config.vec_env} workers with progress shaping, the shipped recipe's "
              f"model; best of {args.repeats} interleaved repeats of {args.steps} env steps per phase."), "",
             "| phase | env steps/s | / env alone |", "|---|---|---|"]
    lines += [f"| {p} | {best[p]:,.0f} | {best[p] / alone:.2f} |" for p in PHASES]
    atomic_write(HERE / "throughput.md", "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
