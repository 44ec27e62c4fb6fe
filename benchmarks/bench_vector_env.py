"""Batched vector env speed: time per crowd-step of ``BatchedCrowdEnv`` against the bare pyrvo floor and the single env.

A *crowd-step* is one transition of one sub-env. For B = 1, 8, 64, 256 crowds of N humans (5 by
default; ``--humans 5 10 20`` for more), measured in one process:

- batched: ``gym.make_vec("CrowdCircle-v0", num_envs=B, vectorization_mode="vector_entry_point")``
  under seeded random ``Discrete(81)`` actions, episodes ending naturally and autoreset (Gymnasium's
  NEXT_STEP: the call after an episode ends resets that sub-env; those reset calls are not counted as
  crowd-steps, their time is). Time per crowd-step = wall time / crowd-steps.
- floor: :func:`bench_env.floor_run` (one ``pyrvo.RVOSimulator`` with the same N humans, per step:
  preferred velocities in, ``do_step``, velocities out, p += v dt), with a new simulator at the
  batched run's mean episode length ("resets included"), run for ``--floor-steps`` steps.
- single env: :func:`bench_env.env_run` of ``gym.make("CrowdCircle-v0")`` (its time per step with
  resets included), the same random-action protocol.

Every configuration runs ``--repeats`` times, interleaved (single, batched B = 1, floor, batched
B = 8, floor, ...), and the best run of each is kept. Times are this process's CPU time
(``time.process_time``, for all three): on a shared, loaded machine wall time mostly measures the
other processes, CPU time does not (cache contention remains); the ratios are the headline.

    python benchmarks/bench_vector_env.py [--crowd-steps 12800] [--min-calls 300] [--repeats 3] [--humans 5]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))  # bench_env, beside this file, from any working directory

from bench_env import env_run, floor_run  # noqa: E402

import crowdnav_env  # noqa: E402  (registers the ids)
from crowdnav_env.atomic import atomic_write  # noqa: E402
from rgl_agent.evaluation.provenance import git_rev, machine  # noqa: E402

RESULTS = HERE / "results"
BATCH_SIZES = (1, 8, 64, 256)


CLOCK = time.process_time


def batched_run(human_num: int, num_envs: int, crowd_steps: int, min_calls: int, seed: int = 0) -> dict[str, float]:
    """Seconds per crowd-step of the batched env over about ``crowd_steps`` transitions, at least
    ``min_calls`` steps of the whole batch (so that every sub-env ends several episodes; autoresets
    included, the first reset not, as in ``bench_env.env_run``), and the mean episode length in steps."""
    envs = gym.make_vec("CrowdCircle-v0", num_envs=num_envs, vectorization_mode="vector_entry_point",
                        human_num=human_num)
    calls = max(crowd_steps // num_envs, min_calls)
    envs.action_space.seed(seed)
    actions = [envs.action_space.sample() for _ in range(calls)]
    clock = CLOCK
    envs.reset(seed=seed)
    t0 = clock()
    resetting = np.zeros(num_envs, dtype=bool)
    transitions = episodes = 0
    for a in actions:
        _, _, term, trunc, _ = envs.step(a)
        transitions += num_envs - int(resetting.sum())  # NEXT_STEP: a resetting sub-env makes no transition
        resetting = term | trunc
        episodes += int(resetting.sum())
    total = clock() - t0
    envs.close()
    return {"per_crowd_step_s": total / transitions, "mean_episode_steps": transitions / max(episodes, 1)}


def measure(human_num: int, crowd_steps: int, min_calls: int, floor_steps: int, single_steps: int,
            repeats: int) -> list[dict]:
    best: dict[int, dict[str, float]] = {}
    floor: dict[int, float] = {}
    single = float("inf")
    for _ in range(repeats):  # interleaved; the best of the repeats is kept
        single = min(single, env_run(human_num, "discrete", "gym.make", single_steps, clock=CLOCK)["total_per_step_s"])
        for b in BATCH_SIZES:
            r = batched_run(human_num, b, crowd_steps, min_calls)
            if b not in best or r["per_crowd_step_s"] < best[b]["per_crowd_step_s"]:
                best[b] = r
            f = floor_run(human_num, floor_steps, r["mean_episode_steps"], clock=CLOCK)
            floor[b] = min(floor.get(b, f), f)
    rows = []
    for b, r in best.items():
        t = r["per_crowd_step_s"]
        rows.append({
            "humans": human_num, "num_envs": b, "batched_us_per_crowd_step": t * 1e6,
            "floor_with_resets_us_per_step": floor[b] * 1e6, "single_env_us_per_step": single * 1e6,
            "mean_episode_steps": r["mean_episode_steps"], "batched_over_floor": t / floor[b],
            "speedup_over_single_env": single / t, "crowd_steps_per_s": 1.0 / t,
        })
    return rows


def write(rows: list[dict[str, Any]], meta: dict[str, Any], out: Path) -> None:
    atomic_write(out / "vector_env_speed.json", json.dumps({"meta": meta, "rows": rows}, indent=2) + "\n")
    m = meta["machine"]
    lines = [
        "# Batched vector env speed: time per crowd-step against the pyrvo floor and the single env",
        "",
        f"Command: `{meta['command']}`  ",
        (f"Machine: {m['cpu']}, {m['nproc']} cores (shared; load average {meta['load_average']} at the start), "
         f"Python {m['python']}  "),
        (f"Commit of the crowdnav_env measured: {meta['git']}, {meta['date']}; best of {meta['repeats']} interleaved "
         f"runs; about {meta['crowd_steps']} crowd-steps (at least {meta['min_calls']} batched steps) per batched "
         "run."),
        "",
        ("Times are this process's CPU time (`time.process_time`). "
         "Random `Discrete(81)` actions, episodes end naturally, resets included everywhere. *batched*: "
         "`gym.make_vec(..., vectorization_mode=\"vector_entry_point\")`, time per crowd-step (one sub-env "
         "transition). *floor*: `bench_env.floor_run`, one bare pyrvo simulator with the same humans, a new one "
         "at the batched run's mean episode length. *single*: `gym.make(\"CrowdCircle-v0\")`, time per step."),
        "",
        ("| humans | B | batched us/crowd-step | floor us/step | batched / floor | single env us/step "
         "| speed-up over single | crowd-steps/s | episode (steps) |"),
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['humans']} | {r['num_envs']} | {r['batched_us_per_crowd_step']:.1f} "
            f"| {r['floor_with_resets_us_per_step']:.1f} | {r['batched_over_floor']:.2f} "
            f"| {r['single_env_us_per_step']:.1f} | {r['speedup_over_single_env']:.2f} "
            f"| {r['crowd_steps_per_s']:,.0f} | {r['mean_episode_steps']:.1f} |"
        )
    atomic_write(out / "vector_env_speed.md", "\n".join(lines) + "\n")
    print("\n".join(lines))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--crowd-steps", type=int, default=12800, help="crowd-steps per batched run")
    ap.add_argument("--min-calls", type=int, default=300, help="at least this many batched steps per run")
    ap.add_argument("--floor-steps", type=int, default=3000, help="steps per floor run")
    ap.add_argument("--single-steps", type=int, default=2000, help="steps per single-env run")
    ap.add_argument("--repeats", type=int, default=3, help="interleaved runs per configuration (best kept)")
    ap.add_argument("--humans", type=int, nargs="+", default=[5])
    ap.add_argument("--out", type=Path, default=RESULTS, help="output folder (default: benchmarks/results)")
    args = ap.parse_args(argv)
    for name in ("crowd_steps", "min_calls", "floor_steps", "single_steps", "repeats"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    meta = {
        "command": ("python benchmarks/bench_vector_env.py " + " ".join(argv if argv is not None else sys.argv[1:]))
        .strip(),
        "machine": machine(), "crowd_steps": args.crowd_steps, "min_calls": args.min_calls, "repeats": args.repeats,
        "load_average": " ".join(f"{x:.1f}" for x in os.getloadavg()),
        "clock": "time.process_time", "date": time.strftime("%Y-%m-%d"),
        "git": git_rev(Path(crowdnav_env.__file__).resolve().parent),
    }
    rows = []
    for n in args.humans:
        rows += measure(n, args.crowd_steps, args.min_calls, args.floor_steps, args.single_steps, args.repeats)
        print(f"N={n} done", flush=True)
    write(rows, meta, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
