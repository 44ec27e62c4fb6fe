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
  nodes, with obstacle nodes through the planner's fast paths (the NumPy search's kernels and the lean
  torch evaluator read obstacle nodes) and with obstacle nodes as the planner ran them before (no
  NumPy search and no lean value evaluator: the value module's own forward). The networks with and
  without obstacle nodes share every parameter but f_o (drawn last from the same seed).
- Batched decision time: the same policies' ``plan`` on a batch of 16 observations (the lean torch
  path; the training collector plans its envs' observations so).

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
BATCH = 16  # observations per batched decision (as the training collector's envs)
SINGLES = 8  # of them timed one by one per round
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


def _as_before(policy):
    """``policy`` planning as before the planner's fast paths read obstacle nodes: its planner's cached
    NumPy search is set to none and its lean value evaluator to none for the current modules, so
    ``plan`` takes the lean torch path and calls the value module's own forward there."""
    planner = policy.planner
    planner._numpy_for, planner._numpy = (planner.value_net, getattr(policy, "motion_net", None)), None
    planner._lean = (None, planner._lean_evaluators()[1])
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
        policies[f"{method} obstacle nodes, fast paths"] = fresh(obstacle_nodes=True)
        policies[f"{method} obstacle nodes, module (before)"] = _as_before(fresh(obstacle_nodes=True))
    return policies


def _timed(calls: dict[str, object], rounds: int) -> dict[str, dict[str, float]]:
    """Median wall and thread-CPU ms of each function of ``calls`` (called with no argument), the functions
    taking turns round by round (a noisy machine slows all alike)."""
    wall: dict[str, list[float]] = {k: [] for k in calls}
    cpu: dict[str, list[float]] = {k: [] for k in calls}
    for _ in range(rounds):
        for name, call in calls.items():
            t0, c0 = time.perf_counter(), time.thread_time()
            call()
            cpu[name].append(1e3 * (time.thread_time() - c0))
            wall[name].append(1e3 * (time.perf_counter() - t0))
    return {k: {"wall_ms": statistics.median(wall[k]), "cpu_ms": statistics.median(cpu[k])} for k in calls}


def _decision_times(rounds: int) -> tuple[dict[str, dict[str, float]], dict[str, dict[str, float]], dict[str, bool]]:
    """Median wall and thread-CPU ms per single-observation decision (``predict``) and per batched decision
    of BATCH observations (``plan``, the training collector's call) of each policy of :func:`_planners`,
    and, per method, whether the fast paths and the module path chose the same actions on the timed
    observations (one by one and batched)."""
    env = gym.make(WORLD)
    policies = _planners(env.observation_space, env.action_space)
    observations = _observations(BATCH)
    batch = {k: np.stack([o[k] for o in observations]) for k in observations[0]}

    def single(policy):
        return lambda: [policy.predict(o, deterministic=True) for o in observations[:SINGLES]]

    singles = _timed({k: single(p) for k, p in policies.items()}, rounds)
    singles = {k: {c: v / SINGLES for c, v in t.items()} for k, t in singles.items()}
    batched = _timed({k: (lambda p=p: p.plan(batch)) for k, p in policies.items()}, rounds)
    same = {}
    for method in NODE_METHODS:
        fast, slow = (policies[f"{method} obstacle nodes, {kind}"] for kind in ("fast paths", "module (before)"))
        same[method] = (all(int(fast.predict(o, deterministic=True)[0]) == int(slow.predict(o, deterministic=True)[0])
                            for o in observations)
                        and bool(torch.equal(fast.plan(batch).action, slow.plan(batch).action)))
    return singles, batched, same


def _decision_table(times: dict[str, dict[str, float]], what: str) -> list[str]:
    lines = [f"{what} Ratios: to the same method's network without obstacle nodes (thread CPU time), and the "
             "obstacle-node module path (before) over the fast paths:", "",
             "| planner | wall ms | cpu ms | cpu ratio to no obstacle nodes | speed-up of the fast paths "
             "(cpu / wall) |",
             "|---|---|---|---|---|"]
    for k, v in times.items():
        method = k.split(" ")[0]
        base = times.get(f"{method} no obstacle nodes")
        ratio = f"{v['cpu_ms'] / base['cpu_ms']:.2f}" if base is not None and "shipped" not in k else "-"
        speedup = "-"
        if k.endswith("fast paths"):
            before = times[f"{method} obstacle nodes, module (before)"]
            speedup = f"{before['cpu_ms'] / v['cpu_ms']:.1f} / {before['wall_ms'] / v['wall_ms']:.1f}"
        lines.append(f"| {k} | {v['wall_ms']:.2f} | {v['cpu_ms']:.2f} | {ratio} | {speedup} |")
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
    singles, batched, same = _decision_times(args.rounds)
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
    lines += _decision_table(singles, f"Decision time of one observation (`policy.predict`: the NumPy search), median "
                             f"over {args.rounds} alternating rounds of {SINGLES} observations; *cpu*: "
                             "`time.thread_time` of the benchmark's thread.")
    lines += [""] + _decision_table(batched, f"Decision time of a batch of {BATCH} observations (`policy.plan`: "
                                    "the lean torch path, as the training collector calls it), median over "
                                    f"{args.rounds} alternating rounds.")
    lines += ["", f"Same actions from the fast paths and the module path on the {BATCH} timed observations, one by "
              "one and batched: " + ", ".join(f"{m} {same[m]}" for m in NODE_METHODS) + "."]
    table = "\n".join(lines) + "\n"
    print(table)
    if args.out is not None:
        atomic_write(args.out, table.encode())
        payload = {"command": command, "machine": m, "episodes": rows, "decision_ms": singles,
                   f"batch{BATCH}_decision_ms": batched, "same_actions": same,
                   "seeds": [seeds[0], seeds[-1]] if seeds else []}
        atomic_write(args.out.with_suffix(".json"), json.dumps(payload, indent=1, sort_keys=True).encode())


if __name__ == "__main__":
    np.set_printoptions(precision=3)
    main()
