"""Decision speed of the shipped rgl_agent policies: the lean planner against the reference one.

For every shipped method (``rgl_agent.load_pretrained(name, seed=0)``) and crowd size (5, 10, 20
humans: the networks take any crowd size, so each checkpoint is loaded with the observation
space of the bigger env), with torch on one thread, in one process:

- single decision: ms per ``policy.predict`` of one observation (the full user path: dict
  checks, tensor conversion, planning), median over many calls, for the lean planner
  (``Planner(reference=False)``, the default) and the reference planner (``reference=True``: the
  modules' own ``forward`` under ``no_grad``, the code before the lean path); both paths are
  timed in alternating rounds so a noisy machine slows both alike, and their ratio is the
  speedup;
- network calls per decision: module forward calls counted by forward hooks on the value and
  motion networks during one reference decision, and the lean planner's own counter
  (``PlanResult.forward_calls``; its kernels bypass ``nn.Module.__call__``, so hooks cannot see
  them);
- batched throughput: decisions per second of one ``predict`` on a stacked batch of 64
  observations (as a VecEnv calls it), both paths.

Observations come from real ``CrowdCircle-v0`` episodes (a few steps into each).
Writes ``benchmarks/results/agents_speed.{md,json}``.

    python benchmarks/bench_agents.py            # full run
    python benchmarks/bench_agents.py --quick    # fewer calls, for a smoke check
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

import crowdnav_env
import rgl_agent
from crowdnav_env.atomic import atomic_write
from crowdnav_env.observation import observation_slots
from crowdnav_env.observation import observation_space as make_observation_space
from rgl_agent.evaluation.provenance import git_rev, machine
from rgl_agent.pretrained import PRETRAINED_NAMES

RESULTS = Path(__file__).resolve().parent / "results"
HUMANS = (5, 10, 20)
BATCH = 64
TARGET_MS = 1.0


def observations(human_num: int, n: int, seed: int = 0) -> list[dict[str, np.ndarray]]:
    """n observations, each a few steps into a different seeded episode."""
    env = gym.make("CrowdCircle-v0", human_num=human_num)
    out = []
    for i in range(n):
        obs, _ = env.reset(seed=seed + i)
        for _ in range(i % 7):
            nxt, _, terminated, truncated, _ = env.step(1 + 4 * 5 + 3)
            if terminated or truncated:
                break
            obs = nxt
        out.append(obs)
    env.close()
    return out


def load(name: str, human_num: int):
    cfg = crowdnav_env.CrowdNavConfig(human_num=human_num)
    space = make_observation_space(cfg, observation_slots(human_num, 1))
    return rgl_agent.load_pretrained(name, seed=None if name == "orca" else 0, observation_space=space)


def alternate(fns: dict[str, Callable[[], Any]], calls: int, rounds: int) -> dict[str, list[float]]:
    """Seconds per call of each function, ``calls`` calls per round, the functions taking turns
    round by round (after one warm-up call each)."""
    for f in fns.values():
        f()
    times: dict[str, list[float]] = {k: [] for k in fns}
    clock = time.perf_counter
    for _ in range(rounds):
        for k, f in fns.items():
            for _ in range(calls):
                t = clock()
                f()
                times[k].append(clock() - t)
    return times


def hook_count(policy, obs: dict[str, np.ndarray]) -> int:
    """Forward calls of the value and motion modules during one reference decision."""
    count = [0]
    mods = [m for m in (policy.value_net, getattr(policy, "motion_net", None)) if m is not None]
    handles = [m.register_forward_hook(lambda *_: count.__setitem__(0, count[0] + 1)) for m in mods]
    try:
        policy.planner.plan(*policy.observation_tensors(obs), reference=True)
    finally:
        for h in handles:
            h.remove()
    return count[0]


def set_reference(policy, reference: bool) -> None:
    if hasattr(policy, "planner"):
        policy.planner.reference = reference


def measure(name: str, human_num: int, obs: list[dict[str, np.ndarray]], calls: int, rounds: int) -> dict[str, Any]:
    policy = load(name, human_num)
    one, batch = obs[0], {k: np.stack([o[k] for o in obs[:BATCH]]) for k in obs[0]}
    planner = hasattr(policy, "planner")

    def single(reference: bool) -> Callable[[], Any]:
        def f():
            set_reference(policy, reference)
            return policy.predict(one, deterministic=True)
        return f

    def batched(reference: bool) -> Callable[[], Any]:
        def f():
            set_reference(policy, reference)
            return policy.predict(batch, deterministic=True)
        return f

    fns = {"lean": single(False)} | ({"reference": single(True)} if planner else {})
    t1 = alternate(fns, calls, rounds)
    fnb = {"lean": batched(False)} | ({"reference": batched(True)} if planner else {})
    tb = alternate(fnb, max(1, calls // 16), rounds)
    set_reference(policy, False)
    row: dict[str, Any] = {"policy": name, "humans": human_num, "samples_single": len(t1["lean"])}
    for k in fns:
        row[f"{k}_ms"] = statistics.median(t1[k]) * 1e3
        row[f"{k}_min_ms"] = min(t1[k]) * 1e3  # the least disturbed call
        row[f"{k}_b{BATCH}_per_s"] = BATCH / statistics.median(tb[k])
    if planner:
        row["speedup"] = row["reference_ms"] / row["lean_ms"]
        row["speedup_min"] = row["reference_min_ms"] / row["lean_min_ms"]
        row[f"speedup_b{BATCH}"] = row[f"lean_b{BATCH}_per_s"] / row[f"reference_b{BATCH}_per_s"]
        row["calls_hooks_reference"] = hook_count(policy, one)
        row["calls_counter_lean"] = policy.plan(one).forward_calls
        row[f"calls_counter_lean_b{BATCH}"] = policy.plan(batch).forward_calls
        lean_a = policy.plan(batch).action
        ref_a = policy.planner.plan(*policy.observation_tensors(batch), reference=True).action
        row["same_actions_b64"] = bool(torch.equal(lean_a, ref_a))
    return row


def fmt(row: dict[str, Any], key: str, spec: str) -> str:
    return format(row[key], spec) if key in row else "-"


def write(rows: list[dict], meta: dict[str, Any]) -> None:
    atomic_write(RESULTS / "agents_speed.json", json.dumps({"meta": meta, "rows": rows}, indent=2) + "\n")
    m = meta["machine"]
    lines = [
        "# rgl_agent decision speed: lean planner against the reference planner",
        "",
        f"Command: `{meta['command']}`  ",
        (
            f"Machine: {m['cpu']}, {m['nproc']} cores (shared with other jobs: load average {meta['load_average']} "
            f"at the start); Python {m['python']}, torch {meta['torch']}, {meta['torch_threads']} torch thread  "
        ),
        f"Commit: {meta['git']}, {meta['date']}",
        "",
        (
            "Shipped checkpoints (`load_pretrained(name, seed=0)`; for 10 and 20 humans loaded with the bigger env's "
            "observation space). *ms*: median of "
            f"{rows[0]['samples_single']} single-observation `policy.predict` calls per path, the two paths in "
            "alternating rounds in the same process (the ratio is the robust number on this shared machine). "
            f"*b{BATCH}/s*: decisions per second of one `predict` on a batch of {BATCH}. *calls*: network forward "
            "calls per decision, counted by forward hooks on the modules (reference path) and by the lean planner's "
            f"counter (one observation / batch of {BATCH}). *same actions*: lean and reference choose the same action "
            f"for all {BATCH} observations of the batch."
        ),
        "",
        (
            f"| policy | humans | lean ms | reference ms | speedup | lean / ref min ms (speedup) | lean b{BATCH}/s | "
            f"reference b{BATCH}/s | batched speedup | calls (hooks, ref) | calls (counter, lean: 1 / b64) "
            "| same actions |"
        ),
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        calls_lean = (f"{r['calls_counter_lean']} / {r[f'calls_counter_lean_b{BATCH}']}"
                      if "calls_counter_lean" in r else "-")
        lines.append(
            f"| {r['policy']} | {r['humans']} | {fmt(r, 'lean_ms', '.3f')} | {fmt(r, 'reference_ms', '.3f')} | "
            f"{fmt(r, 'speedup', '.2f')} | {fmt(r, 'lean_min_ms', '.3f')} / {fmt(r, 'reference_min_ms', '.3f')} "
            f"({fmt(r, 'speedup_min', '.2f')}) | {fmt(r, f'lean_b{BATCH}_per_s', '.0f')} | "
            f"{fmt(r, f'reference_b{BATCH}_per_s', '.0f')} | {fmt(r, f'speedup_b{BATCH}', '.2f')} | "
            f"{r.get('calls_hooks_reference', '-')} | {calls_lean} | {r.get('same_actions_b64', '-')} |"
        )
    target = next(r for r in rows if r["policy"] == "mp-rgl-multistep" and r["humans"] == 5)
    lines += [
        "",
        (f"Target: MP-RGL-Multistep (d=2, w=2), 5 humans, <= {TARGET_MS:g} ms per single decision on one thread and "
        f">= 3x the reference in the same run. Measured: {target['lean_ms']:.3f} ms lean, "
        f"{target['reference_ms']:.3f} ms reference, {target['speedup']:.2f}x (medians); least disturbed calls "
        f"{target['lean_min_ms']:.3f} ms against {target['reference_min_ms']:.3f} ms ({target['speedup_min']:.2f}x)."),
        "",
        "ORCA is not a planner (one RVO2 step per decision): it has no reference path and no network calls.",
        "",
    ]
    atomic_write(RESULTS / "agents_speed.md", "\n".join(lines))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=40, help="single decisions per round and path")
    parser.add_argument("--rounds", type=int, default=8, help="alternating timing rounds")
    parser.add_argument("--humans", type=int, nargs="+", default=list(HUMANS))
    parser.add_argument("--quick", action="store_true", help="3 rounds of 10 calls")
    parser.add_argument("--no-write", action="store_true", help="print only")
    args = parser.parse_args(argv)
    if args.quick:
        args.rounds, args.calls = 3, 10
    torch.set_num_threads(1)
    import os

    meta = {
        "command": "python benchmarks/bench_agents.py " + " ".join(argv if argv is not None else sys.argv[1:]),
        "machine": machine(), "torch": torch.__version__, "torch_threads": torch.get_num_threads(),
        "load_average": " ".join(f"{x:.1f}" for x in os.getloadavg()),
        "date": time.strftime("%Y-%m-%d"), "git": git_rev(RESULTS),
    }
    meta["command"] = meta["command"].strip()
    rows = []
    for n in args.humans:
        obs = observations(n, BATCH)
        for name in PRETRAINED_NAMES:
            row = measure(name, n, obs, args.calls, args.rounds)
            rows.append(row)
            print(f"{name:18s} N={n:2d}  lean {row['lean_ms']:7.3f} ms  ref {fmt(row, 'reference_ms', '7.3f')} ms  "
                  f"x{fmt(row, 'speedup', '.2f')}  b{BATCH} {row[f'lean_b{BATCH}_per_s']:8.0f}/s vs "
                  f"{fmt(row, f'reference_b{BATCH}_per_s', '8.0f')}/s  calls {row.get('calls_hooks_reference', 0)}",
                  flush=True)
    if not args.no_write:
        write(rows, meta)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
