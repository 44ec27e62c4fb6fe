"""The shipped planners in CrowdObstacles-v0 with and without the obstacle-aware reward model, and the
decision-time cost of obstacle collisions in the reward model and of obstacle nodes in the value graph.

- Episodes: the shipped ``rgl-linear``, ``mp-rgl-onestep`` and ``mp-rgl-multistep`` (training seed 0,
  crowd-only value networks) on the first ``--seeds`` test seeds of CrowdObstacles-v0, once blind to the
  obstacles (the policy's observation space lacks the obstacle keys: the planner as before obstacle
  collisions entered its reward model) and once reading them (a candidate step whose swept disc touches
  an edge is a predicted collision).
- Decision time: median ms per ``policy.predict`` of one observation, timed in alternating rounds in
  one process (the ratios are what to read on a loaded machine), on the wall clock and on the CPU
  time of the benchmark's thread (``time.thread_time``: less disturbed by other jobs): the shipped
  MP-RGL-Multistep blind and with the obstacle reward (the NumPy search), then, for RGL-Linear and
  MP-RGL-Multistep (d=2, w=2) with untrained networks (seed 0), the value network without obstacle
  nodes, with obstacle nodes through the NumPy search (its kernels read the obstacle nodes) and with
  obstacle nodes through the path the planner took before those kernels existed (no NumPy search:
  the lean torch path, which calls the value module's own forward). The networks with and without
  obstacle nodes share every parameter but f_o (drawn last from the same seed).

Run from the repository root: ``python benchmarks/obstacle_planner.py [--seeds 100] [--out FILE.md]``;
``--seeds 0`` times the decisions only.
"""

from __future__ import annotations

import argparse
import json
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
from rgl_agent.evaluation.provenance import git_rev, machine

METHODS = ("rgl-linear", "mp-rgl-onestep", "mp-rgl-multistep")
NODE_METHODS = ("rgl-linear", "mp-rgl-multistep")  # the decision-time comparison of obstacle nodes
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


def _without_numpy_search(policy):
    """``policy`` planning as before the NumPy kernels read obstacle nodes: its planner's cached NumPy
    search is set to none for the current modules, so ``plan`` takes the lean torch path (which calls
    the value module's own forward for a network with obstacle nodes)."""
    planner = policy.planner
    planner._numpy_for, planner._numpy = (planner.value_net, getattr(policy, "motion_net", None)), None
    return policy


def _planners(space, action_space) -> dict[str, object]:
    """The timed policies, by label (see the module docstring)."""
    policies = {
        "mp-rgl-multistep shipped, blind": load_pretrained("mp-rgl-multistep", seed=0,
                                                           observation_space=_crowd_space(space)),
        "mp-rgl-multistep shipped, obstacle reward": load_pretrained("mp-rgl-multistep", seed=0,
                                                                     observation_space=space),
    }
    for method in NODE_METHODS:
        def fresh(**kw):
            return make_policy(method, space, action_space, seed=0, mask_terminal=True, **kw)

        policies[f"{method} no obstacle nodes"] = fresh()
        policies[f"{method} obstacle nodes, NumPy kernel"] = fresh(obstacle_nodes=True)
        policies[f"{method} obstacle nodes, module (before)"] = _without_numpy_search(fresh(obstacle_nodes=True))
    return policies


def _decision_times(rounds: int) -> tuple[dict[str, dict[str, float]], dict[str, bool]]:
    """Median wall and thread-CPU ms per decision of each policy of :func:`_planners`, and, per method,
    whether the NumPy kernel and the module path chose the same action on every timed observation."""
    env = gym.make(WORLD)
    policies = _planners(env.observation_space, env.action_space)
    observations = _observations(20)
    wall: dict[str, list[float]] = {k: [] for k in policies}
    cpu: dict[str, list[float]] = {k: [] for k in policies}
    for _ in range(rounds):
        for name, policy in policies.items():  # alternating: a noisy machine slows all alike
            for obs in observations:
                t0, c0 = time.perf_counter(), time.thread_time()
                policy.predict(obs, deterministic=True)
                cpu[name].append(1e3 * (time.thread_time() - c0))
                wall[name].append(1e3 * (time.perf_counter() - t0))
    same = {}
    for method in NODE_METHODS:
        fast, slow = (policies[f"{method} obstacle nodes, {kind}"] for kind in ("NumPy kernel", "module (before)"))
        same[method] = all(int(fast.predict(o, deterministic=True)[0]) == int(slow.predict(o, deterministic=True)[0])
                           for o in observations)
    times = {k: {"wall_ms": statistics.median(wall[k]), "cpu_ms": statistics.median(cpu[k])} for k in policies}
    return times, same


def _decision_table(times: dict[str, dict[str, float]], same: dict[str, bool], rounds: int) -> list[str]:
    lines = [f"Decision time, one observation (`policy.predict`; median over {rounds} alternating rounds of 20 "
             "observations; *cpu*: `time.thread_time` of the benchmark's thread). Ratios: to the same method's "
             "network without obstacle nodes, and the obstacle-node module path (before) over the NumPy kernel:", "",
             "| planner | wall ms | cpu ms | cpu ratio to no obstacle nodes | speed-up of the kernel (cpu / wall) |",
             "|---|---|---|---|---|"]
    for k, v in times.items():
        method = k.split(" ")[0]
        base = times.get(f"{method} no obstacle nodes")
        ratio = f"{v['cpu_ms'] / base['cpu_ms']:.2f}" if base is not None and "shipped" not in k else "-"
        speedup = "-"
        if k.endswith("NumPy kernel"):
            before = times[f"{method} obstacle nodes, module (before)"]
            speedup = f"{before['cpu_ms'] / v['cpu_ms']:.1f} / {before['wall_ms'] / v['wall_ms']:.1f}"
        lines.append(f"| {k} | {v['wall_ms']:.2f} | {v['cpu_ms']:.2f} | {ratio} | {speedup} |")
    lines += ["", "Same action from the NumPy kernel and the module path on all 20 timed observations: "
              + ", ".join(f"{m} {same[m]}" for m in NODE_METHODS) + "."]
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=100, help="how many test seeds (0: decision times only)")
    parser.add_argument("--rounds", type=int, default=10, help="timing rounds of 20 decisions per planner")
    parser.add_argument("--out", type=Path, default=None, help="markdown file to write (json next to it)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    seeds = benchmark_seeds("test")[: args.seeds]
    rows = _episodes(seeds) if seeds else []
    times, same = _decision_times(args.rounds)
    command = "python benchmarks/obstacle_planner.py " + " ".join(sys.argv[1:])
    m = machine()
    lines = [f"# Planners in {WORLD}: the obstacle-aware reward model and obstacle nodes", "",
             f"Command: `{command}`; machine: {m['cpu']}, {m['nproc']} cores, Python {m['python']}, torch "
             f"{torch.__version__} on 1 thread (shared machine under load: read the ratios); commit "
             f"{git_rev(Path(__file__).resolve().parent)}.", ""]
    if rows:
        lines += [f"{len(seeds)} test seeds ({seeds[0]}..{seeds[-1]}), shipped checkpoints (training seed 0).", "",
                  "| method | planner | success | collision | timeout | wall s |", "|---|---|---|---|---|---|"]
        lines += [f"| {r['method']} | {r['planner']} | {r['success']:.2f} | {r['collision']:.2f} | "
                  f"{r['timeout']:.2f} | {r['wall_s']:.1f} |" for r in rows]
        lines.append("")
    lines += _decision_table(times, same, args.rounds)
    table = "\n".join(lines) + "\n"
    print(table)
    if args.out is not None:
        atomic_write(args.out, table.encode())
        payload = {"command": command, "machine": m, "episodes": rows, "decision_ms": times, "same_actions": same,
                   "seeds": [seeds[0], seeds[-1]] if seeds else []}
        atomic_write(args.out.with_suffix(".json"), json.dumps(payload, indent=1, sort_keys=True).encode())


if __name__ == "__main__":
    np.set_printoptions(precision=3)
    main()
