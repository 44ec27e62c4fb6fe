"""Env speed: single-env steps per second under random actions, against a pyrvo-only floor.

The floor is the least work any faithful simulator of these humans does per step (REFERENCE
section 2): for every human write position, velocity and preferred velocity into RVO2, run
``do_step``, read the new velocity back, and integrate p += v dt. It runs in the same process,
interleaved with the env runs, so the ratio is robust to a noisy machine.

Usage: python -m benchmarks.bench_env [--steps 20000] [--repeats 5] [--out benchmarks/results]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pyrvo

import crowdnav_env  # noqa: F401  (registers the ids)
from crowdnav_env import CrowdNavConfig
from crowdnav_env.scenarios import spawn

from .common import git_rev, machine, write_atomic


def floor_steps_per_second(human_num: int, steps: int, seed: int = 0) -> float:
    """Bare pyrvo loop over the same humans (one RVO2 simulation, ORCA parameters of the env)."""
    cfg = CrowdNavConfig(human_num=human_num)
    _, humans = spawn(cfg, np.random.default_rng(seed))
    o = cfg.orca
    sim = pyrvo.RVOSimulator(cfg.time_step, o.neighbor_dist, o.max_neighbors, o.time_horizon, o.time_horizon_obst, 0.31, 1.0)
    for p in humans.position.tolist():
        sim.add_agent(p, o.neighbor_dist, o.max_neighbors, o.time_horizon, o.time_horizon_obst, 0.31, 1.0)
    pos, vel, goal = humans.position.copy(), humans.velocity.copy(), humans.goal.copy()
    start0 = pos.copy()
    n = human_num
    t0 = time.perf_counter()
    for step in range(steps):
        d = goal - pos
        dist = np.hypot(d[:, 0], d[:, 1])
        pref = d * np.where(dist > 1.0, 1.0 / np.maximum(dist, 1.0), 1.0)[:, None]
        for i, (p, v, w) in enumerate(zip(pos.tolist(), vel.tolist(), pref.tolist())):
            sim.set_agent_position(i, p)
            sim.set_agent_velocity(i, v)
            sim.set_agent_pref_velocity(i, w)
        sim.do_step()
        vel = np.array([sim.get_agent_velocity(i).to_tuple() for i in range(n)])
        pos = pos + vel * cfg.time_step
        if step % 120 == 119:  # a new "episode" every 120 steps, as the env does
            pos, vel = start0.copy(), np.zeros_like(vel)
    return steps / (time.perf_counter() - t0)


def env_speed(human_num: int, steps: int, unwrapped: bool, seed: int = 0) -> dict[str, float]:
    """gym.make('CrowdCircle-v0') (with its default wrappers) or the bare env under random
    discrete actions: steps per second with resets included, and mean step and reset times (s)."""
    env = gym.make("CrowdCircle-v0", human_num=human_num)
    if unwrapped:
        env = env.unwrapped
    rng = np.random.default_rng(seed)
    actions = rng.integers(0, 81, size=steps).tolist()
    clock = time.perf_counter
    env.reset(seed=seed)
    episode, step_time, reset_time, resets = seed, 0.0, 0.0, 0
    t_start = clock()
    for a in actions:
        t0 = clock()
        _, _, term, trunc, _ = env.step(a)
        t1 = clock()
        step_time += t1 - t0
        if term or trunc:
            episode += 1
            env.reset(seed=episode)
            reset_time += clock() - t1
            resets += 1
    total = clock() - t_start
    return {"steps_per_s": steps / total, "step_s": step_time / steps, "reset_s": reset_time / max(resets, 1), "resets": resets}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--humans", type=int, nargs="+", default=[5, 10, 20])
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results"))
    args = ap.parse_args(argv)
    rows = []
    for n in args.humans:
        floor, bare, made = [], [], []
        for _ in range(args.repeats):  # interleaved; the best of the repeats is kept
            floor.append(floor_steps_per_second(n, args.steps))
            bare.append(env_speed(n, args.steps, unwrapped=True))
            made.append(env_speed(n, args.steps, unwrapped=False))
        floor_step = 1.0 / max(floor)
        bare_best = min(bare, key=lambda r: r["step_s"])
        made_best = min(made, key=lambda r: r["step_s"])
        rows.append(
            {
                "humans": n,
                "floor_step_us": floor_step * 1e6,
                "env_step_us": bare_best["step_s"] * 1e6,
                "gym_make_step_us": made_best["step_s"] * 1e6,
                "reset_us": bare_best["reset_s"] * 1e6,
                "env_steps_per_s_with_resets": max(r["steps_per_s"] for r in bare),
                "gym_make_steps_per_s_with_resets": max(r["steps_per_s"] for r in made),
                "env_step_over_floor": bare_best["step_s"] / floor_step,
                "gym_make_step_over_floor": made_best["step_s"] / floor_step,
            }
        )
        print(rows[-1], flush=True)
    command = "python -m benchmarks.bench_env " + " ".join(argv if argv is not None else sys.argv[1:])
    meta = {"command": command.strip(), "machine": machine(), "steps": args.steps, "repeats": args.repeats,
            "date": time.strftime("%Y-%m-%d %H:%M:%S"), "git": git_rev()}
    args.out.mkdir(parents=True, exist_ok=True)
    write_atomic(args.out / "env_speed.json", json.dumps({"meta": meta, "rows": rows}, indent=2))
    lines = [
        "# Env speed: steps per second (single env, random discrete actions, one process)",
        "",
        f"Command: `{meta['command']}`  ",
        f"Machine: {meta['machine']['cpu']}, {meta['machine']['nproc']} cores, Python {meta['machine']['python']}  ",
        f"Commit: {meta['git']}, {meta['date']}; best of {args.repeats} interleaved runs of {args.steps} steps.",
        "",
        "The floor is a bare pyrvo loop driving the same humans (write state, do_step, read velocities, integrate).",
        "",
        "Step times exclude resets; steps/s include them (random actions end episodes early, so",
        "resets are frequent: with 20 humans most episodes end in a collision within a few steps).",
        "",
        "| humans | floor us/step | env us/step | gym.make us/step | env / floor | gym.make / floor | reset us | env steps/s (with resets) | gym.make steps/s (with resets) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['humans']} | {r['floor_step_us']:.1f} | {r['env_step_us']:.1f} | {r['gym_make_step_us']:.1f} "
            f"| {r['env_step_over_floor']:.2f} | {r['gym_make_step_over_floor']:.2f} | {r['reset_us']:.0f} "
            f"| {r['env_steps_per_s_with_resets']:,.0f} | {r['gym_make_steps_per_s_with_resets']:,.0f} |"
        )
    write_atomic(args.out / "env_speed.md", "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
