"""The shipped planners in CrowdObstacles-v0 with and without the obstacle-aware reward model, and the
decision-time cost of obstacle collisions in the reward model and of obstacle nodes in the value graph.

- Episodes: the shipped ``rgl-linear``, ``mp-rgl-onestep`` and ``mp-rgl-multistep`` (training seed 0,
  crowd-only value networks) on the first ``--seeds`` test seeds of CrowdObstacles-v0, once blind to the
  obstacles (the policy's observation space lacks the obstacle keys: the planner as before obstacle
  collisions entered its reward model) and once reading them (a candidate step whose swept disc touches
  an edge is a predicted collision).
- Decision time: median ms per ``policy.predict`` of one observation, timed in alternating rounds in
  one process (the ratios are what to read on a loaded machine): MP-RGL-Multistep blind, with the
  obstacle reward (the NumPy search) and with obstacle nodes (an untrained value network; the planner
  then calls the module's own forward, no NumPy kernel reads obstacle nodes).

Run from the repository root: ``python benchmarks/obstacle_planner.py [--seeds 100] [--out FILE.md]``.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

from crowdnav_env import ENV_IDS, benchmark_seeds
from crowdnav_env.atomic import atomic_write
from rgl_agent import load_pretrained, make_policy
from rgl_agent.evaluation import PolicySpec, evaluate

METHODS = ("rgl-linear", "mp-rgl-onestep", "mp-rgl-multistep")
WORLD = "CrowdObstacles-v0"
CROWD_KEYS = ("robot", "humans", "mask")


def _crowd_space(space: spaces.Dict) -> spaces.Dict:
    return spaces.Dict({k: space[k] for k in CROWD_KEYS})


class _Blind:
    """env -> the shipped ``method`` reading the crowd keys only (module level: picklable)."""

    def __init__(self, method: str) -> None:
        self.method = method

    def __call__(self, env):
        return load_pretrained(self.method, seed=0, observation_space=_crowd_space(env.observation_space))


class _Sighted(_Blind):
    def __call__(self, env):
        return load_pretrained(self.method, seed=0, observation_space=env.observation_space)


def _episodes(seeds: list[int]) -> list[dict]:
    rows = []
    for method in METHODS:
        for label, factory in (("blind", _Blind(method)), ("obstacle reward", _Sighted(method))):
            t0 = time.perf_counter()
            s = evaluate(PolicySpec(method, label=f"{method} {label}", factory=factory), seeds,
                         dict(ENV_IDS[WORLD])).summary
            rows.append({"method": method, "planner": label, **{k: s[k] for k in ("success", "collision", "timeout")},
                         "wall_s": time.perf_counter() - t0})
            print(rows[-1], flush=True)
    return rows


def _observations(n: int) -> list[dict]:
    env = gym.make(WORLD)
    policy = load_pretrained("mp-rgl-multistep", seed=0, observation_space=env.observation_space)
    out = []
    for seed in range(n):
        obs, _ = env.reset(seed=seed)
        for _ in range(3):
            obs, *_ = env.step(policy.predict(obs, deterministic=True)[0])
        out.append(obs)
    env.close()
    return out


def _decision_times(rounds: int) -> dict[str, float]:
    env = gym.make(WORLD)
    space = env.observation_space
    policies = {
        "blind": load_pretrained("mp-rgl-multistep", seed=0, observation_space=_crowd_space(space)),
        "obstacle reward": load_pretrained("mp-rgl-multistep", seed=0, observation_space=space),
        "obstacle reward + obstacle nodes": make_policy("mp-rgl-multistep", space, env.action_space, seed=0,
                                                        obstacle_nodes=True, mask_terminal=True),
    }
    observations = _observations(20)
    times: dict[str, list[float]] = {k: [] for k in policies}
    for _ in range(rounds):
        for name, policy in policies.items():  # alternating: a noisy machine slows all alike
            for obs in observations:
                t0 = time.perf_counter()
                policy.predict(obs, deterministic=True)
                times[name].append(1e3 * (time.perf_counter() - t0))
    return {k: statistics.median(v) for k, v in times.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=100, help="how many test seeds")
    parser.add_argument("--rounds", type=int, default=10, help="timing rounds of 20 decisions per planner")
    parser.add_argument("--out", type=Path, default=None, help="markdown file to write (json next to it)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    seeds = benchmark_seeds("test")[: args.seeds]
    rows = _episodes(seeds)
    times = _decision_times(args.rounds)
    blind = times["blind"]
    command = "python benchmarks/obstacle_planner.py " + " ".join(sys.argv[1:])
    lines = [f"# Shipped planners in {WORLD}: blind to obstacles vs the obstacle-aware reward model", "",
             f"Command: `{command}`; machine: {platform.machine()}, {platform.system()}, torch on 1 thread "
             "(shared 2-core machine under load: read the ratios).", "",
             f"{len(seeds)} test seeds ({seeds[0]}..{seeds[-1]}), shipped checkpoints (training seed 0).", "",
             "| method | planner | success | collision | timeout | wall s |", "|---|---|---|---|---|---|"]
    lines += [f"| {r['method']} | {r['planner']} | {r['success']:.2f} | {r['collision']:.2f} | {r['timeout']:.2f} | "
              f"{r['wall_s']:.1f} |" for r in rows]
    lines += ["", "Decision time of MP-RGL-Multistep, one observation (median ms, ratio to blind):", "",
              "| planner | ms | ratio |", "|---|---|---|"]
    lines += [f"| {k} | {v:.2f} | {v / blind:.2f} |" for k, v in times.items()]
    table = "\n".join(lines) + "\n"
    print(table)
    if args.out is not None:
        atomic_write(args.out, table.encode())
        payload = {"command": command, "episodes": rows, "decision_ms": times, "seeds": [seeds[0], seeds[-1]]}
        atomic_write(args.out.with_suffix(".json"), json.dumps(payload, indent=1, sort_keys=True).encode())


if __name__ == "__main__":
    np.set_printoptions(precision=3)
    main()
