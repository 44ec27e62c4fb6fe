"""Decision speed of the rgl_agent policies (untrained weights; speed does not depend on them).

For each policy and crowd size (5, 10, 20 humans) it measures, with torch on one thread:

- latency: ms per decision for one observation through SB3's ``policy.predict`` (the full user
  path: dict copy, tensor conversion, planning);
- throughput: decisions per second for a batch of 16 and of 64 observations (one ``predict``
  on the stacked batch, as a VecEnv would call it);
- the number of network forward calls per decision (whole batch).

Observations come from real ``CrowdCircle-v0`` episodes (a few steps into each). Each number is
the best of ``--repeats`` timing rounds (the machine is shared; the best round is the least
disturbed one). Writes ``benchmarks/results/agents_speed.{md,json}``.

    python benchmarks/bench_agents.py            # full run
    python benchmarks/bench_agents.py --quick    # fewer rounds, for a smoke check
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import crowdnav_env  # noqa: F401
import rgl_agent
from crowdnav_env import CrowdNavConfig

from benchmarks.common import machine, write_atomic

RESULTS = Path(__file__).resolve().parent / "results"
HUMANS = (5, 10, 20)
BATCHES = (16, 64)


def machine_info() -> dict[str, str | int]:
    return {**machine(), "torch": torch.__version__, "torch_threads": torch.get_num_threads()}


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


def best_time(fn, calls: int, repeats: int) -> float:
    """Best over ``repeats`` rounds of the mean seconds per call of ``fn``."""
    fn()
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - t) / calls)
    return best


def run(repeats: int, calls: int) -> list[dict]:
    rows = []
    for n in HUMANS:
        obs = observations(n, max(BATCHES))
        space = gym.make("CrowdCircle-v0", human_num=n)
        cfg = CrowdNavConfig(human_num=n)
        for name in rgl_agent.POLICY_NAMES:
            policy = rgl_agent.make_policy(name, space.observation_space, space.action_space, config=cfg, seed=0)
            one = obs[0]
            latency = best_time(lambda: policy.predict(one), calls, repeats)
            row = {
                "policy": name,
                "humans": n,
                "latency_ms": latency * 1e3,
                "forward_calls": policy.planner.calls_per_decision() if name != "orca" else 0,
            }
            for b in BATCHES:
                batch = {k: np.stack([o[k] for o in obs[:b]]) for k in one}
                t = best_time(lambda: policy.predict(batch), max(1, calls // b * 4), repeats)
                row[f"throughput_b{b}"] = b / t
                if name != "orca":
                    row[f"forward_calls_b{b}"] = policy.planner.calls_per_decision(batch=b)
            rows.append(row)
            print(
                f"{name:18s} N={n:2d}  {row['latency_ms']:7.2f} ms  "
                + "  ".join(f"b{b}: {row[f'throughput_b{b}']:8.0f}/s" for b in BATCHES)
                + f"  calls {row['forward_calls']}",
                flush=True,
            )
    return rows


def write(rows: list[dict], info: dict, command: str) -> None:
    RESULTS.mkdir(parents=True, exist_ok=True)
    write_atomic(RESULTS / "agents_speed.json", json.dumps({"command": command, "machine": info, "rows": rows}, indent=2) + "\n")
    lines = [
        "# rgl_agent decision speed",
        "",
        f"Command: `{command}`",
        "",
        f"Machine: {info['nproc']} CPUs (`nproc`), {info['cpu']}; Python {info['python']}, torch {info['torch']}, "
        f"{info['torch_threads']} torch thread. Untrained weights. Best of the timing rounds.",
        "",
        "Latency: one observation through `policy.predict` (SB3 path). Throughput: one `predict` on a stacked "
        "batch. Forward calls: network forward passes per decision (value network + motion network; the value "
        "calls are split into chunks of at most 2048 successor states, so large batches make a few more calls).",
        "",
        "| policy | humans | latency (ms) | decisions/s, batch 16 | decisions/s, batch 64 | forward calls (1 obs / b16 / b64) |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        calls = f"{r['forward_calls']} / {r.get('forward_calls_b16', 0)} / {r.get('forward_calls_b64', 0)}"
        lines.append(
            f"| {r['policy']} | {r['humans']} | {r['latency_ms']:.2f} | {r['throughput_b16']:.0f} | "
            f"{r['throughput_b64']:.0f} | {calls} |"
        )
    target = [r for r in rows if r["policy"] == "mp-rgl-multistep" and r["humans"] == 5][0]
    lines += [
        "",
        "Target (issue 4): MP-RGL-Multistep (d=2, w=2), 5 humans: <= 3 ms per decision on one core, >= 2000 "
        f"decisions/s batched. Measured: {target['latency_ms']:.2f} ms, {target['throughput_b16']:.0f}/s (batch 16), "
        f"{target['throughput_b64']:.0f}/s (batch 64).",
        "",
        "Originals (REFERENCE section 7, same machine class, one thread): LM-SARL 124 ms, RGL-Linear 67 ms, "
        "MP-RGL d=1 102 ms, MP-RGL d=2 w=2 340 ms per decision; 162 (Onestep) and 498 (Multistep) unbatched "
        "network calls per decision.",
        "",
    ]
    write_atomic(RESULTS / "agents_speed.md", "\n".join(lines))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7, help="timing rounds (best is kept)")
    parser.add_argument("--calls", type=int, default=50, help="single-observation decisions per round")
    parser.add_argument("--quick", action="store_true", help="3 rounds of 10 calls")
    parser.add_argument("--no-write", action="store_true", help="print only")
    args = parser.parse_args(argv)
    if args.quick:
        args.repeats, args.calls = 3, 10
    torch.set_num_threads(1)
    info = machine_info()
    rows = run(args.repeats, args.calls)
    if not args.no_write:
        write(rows, info, "python benchmarks/bench_agents.py " + " ".join(argv if argv is not None else sys.argv[1:]))


if __name__ == "__main__":
    main()
