"""Soak of the worlds with static obstacles and of the accepted crowd densities.

For each of CrowdCorridor-v0, CrowdDoorway-v0 and CrowdObstacles-v0: ``--steps`` random discrete
steps (episodes reset with consecutive seeds), counting

- human-obstacle penetrations: a human centre closer to an obstacle edge than its radius by
  more than 1e-6 m (or inside a polygon), after every step;
- spawns inside the clearance: a start or goal (robots and humans) closer than
  radius + discomfort_dist to an obstacle, at every reset;
- non-finite values in observations and rewards.

Then the median reset time with 20 humans (CrowdCircle-v0), and for every registered id every
human_num from 0 up to the first one refused at construction, ``--resets`` resets each (any
failure is counted), and ``--dense-resets`` more at the largest accepted human_num of each id (the
density where placement is hardest). Writes ``benchmarks/results/soak_worlds.md``.

    python benchmarks/soak_worlds.py [--steps 100000] [--resets 200] [--dense-resets 100000]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import crowdnav_env
from crowdnav_env import ConfigError
from crowdnav_env.atomic import atomic_write
from crowdnav_env.obstacle_geometry import points_clearance

OBSTACLE_IDS = ("CrowdCorridor-v0", "CrowdDoorway-v0", "CrowdObstacles-v0")
OUT = Path(__file__).resolve().parent / "results" / "soak_worlds.md"


def soak_world(env_id: str, steps: int) -> dict:
    env = gym.make(env_id).unwrapped
    rng = np.random.default_rng(0)
    seed, done, counts = 0, True, {"steps": 0, "episodes": 0, "penetrations": 0, "spawn_violations": 0, "non_finite": 0}
    deepest = 0.0
    t0 = time.perf_counter()
    while counts["steps"] < steps:
        if done:
            obs, _ = env.reset(seed=seed)
            seed += 1
            counts["episodes"] += 1
            sc = env.sim.scenario
            polys, edges = [np.array(p) for p in sc.polygons], env.sim.obstacle_edges
            sep = env.config.discomfort_dist
            for start, goal, r in [(h.start, h.goal, h.radius) for h in sc.humans] + [
                (rb.start, rb.goal, env.config.robot_radius) for rb in sc.robots
            ]:
                if points_clearance(np.array([start, goal]), edges, polys).min() < r + sep:
                    counts["spawn_violations"] += 1
            counts["non_finite"] += sum(int(not np.isfinite(v).all()) for v in obs.values())
        obs, r, term, trunc, _ = env.step(int(rng.integers(81)))
        counts["steps"] += 1
        done = term or trunc
        h = env.sim.humans
        depth = h.radius - points_clearance(h.position, edges, polys)
        deepest = max(deepest, float(depth.max()))
        counts["penetrations"] += int((depth > 1e-6).sum())
        counts["non_finite"] += sum(int(not np.isfinite(v).all()) for v in obs.values()) + int(not np.isfinite(r))
    counts["deepest_overlap_m"] = deepest
    counts["wall_s"] = time.perf_counter() - t0
    return counts


def reset_median(human_num: int, resets: int) -> float:
    env = crowdnav_env.gym_env.CrowdNavEnv(human_num=human_num)
    times = []
    for s in range(resets):
        t0 = time.perf_counter()
        env.reset(seed=s)
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def densities(resets: int, dense_resets: int = 0, max_humans: int = 40) -> list[tuple[str, int, int, int, int, int]]:
    """(id, largest accepted human_num, resets run, failures, dense resets run, dense failures) per
    registered id; the dense resets run at the largest accepted human_num, seeds after the others."""
    rows = []
    for env_id in sorted(crowdnav_env.ENV_IDS):
        failures, ran, largest = 0, 0, -1
        for n in range(max_humans + 1):
            try:
                env = gym.make(env_id, human_num=n).unwrapped
            except ConfigError:
                break
            largest = n
            for s in range(resets):
                try:
                    env.reset(seed=10_000 + s)
                except ConfigError:
                    failures += 1
                ran += 1
        dense_failures = 0
        if dense_resets:
            env = gym.make(env_id, human_num=largest).unwrapped
            for s in range(dense_resets):
                try:
                    env.reset(seed=1_000_000 + s)
                except ConfigError:
                    dense_failures += 1
        rows.append((env_id, largest, ran, failures, dense_resets, dense_failures))
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=100_000, help="random steps per world with obstacles")
    p.add_argument("--resets", type=int, default=200, help="resets at every accepted human_num of every id")
    p.add_argument("--dense-resets", type=int, default=0, help="more resets at each id's largest accepted human_num")
    a = p.parse_args(argv)
    lines = ["# Soak: worlds with obstacles, dense crowds", "",
             (f"`python benchmarks/soak_worlds.py --steps {a.steps} --resets {a.resets} "
              f"--dense-resets {a.dense_resets}` "
              "(random discrete actions)."), "",
             ("| world | steps | episodes | human-obstacle penetrations > 1e-6 m | deepest overlap (m) "
              "| spawns inside clearance | non-finite values | wall (s) |"), "|---|---|---|---|---|---|---|---|"]
    for env_id in OBSTACLE_IDS:
        c = soak_world(env_id, a.steps)
        lines.append(f"| {env_id} | {c['steps']} | {c['episodes']} | {c['penetrations']} | "
                     f"{c['deepest_overlap_m']:.3g} | {c['spawn_violations']} | {c['non_finite']} | "
                     f"{c['wall_s']:.0f} |")
        print(lines[-1], flush=True)
    med = reset_median(20, a.resets)
    lines += ["", ("Deepest overlap is max(0, radius - distance from a human centre to the nearest edge) "
                   "over every step: 0 means no human ever came within its radius of an obstacle."), "",
              f"Median reset time, CrowdCircle-v0 with 20 humans, {a.resets} resets: {1e3 * med:.1f} ms.", "",
              ("| id | largest human_num accepted at construction | resets run (every accepted human_num) "
               "| failed resets | resets at the largest human_num | failed |"),
              "|---|---|---|---|---|---|"]
    for env_id, largest, ran, failures, dense, dense_failures in densities(a.resets, a.dense_resets):
        cap = " (the scan stops at 40)" if largest == 40 else ""
        lines.append(f"| {env_id} | {largest}{cap} | {ran} | {failures} | {dense} | {dense_failures} |")
        print(lines[-1], flush=True)
    atomic_write(OUT, "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
