"""Env speed: steps per second of one env under random actions, against a bare pyrvo floor.

The floor is the least work any simulator of these ORCA humans does per step: one
``pyrvo.RVOSimulator`` with the same N humans (the env's ORCA parameters), and per step: set every
human's preferred velocity (towards its goal), ``do_step``, read every velocity back, integrate
p += v dt in NumPy. "With resets" the floor also starts a new episode (a new simulator with the
humans at their spawn positions; no sampling) at the env's own episode cadence, i.e. after the
mean episode length the env run had with the same N and action type.

Measured, in one process, for N = 5, 10, 20 humans, for discrete (``Discrete(81)``) and
continuous (``Box(2,)``) random actions, through ``gym.make("CrowdCircle-v0")`` (its default
wrappers) and the bare ``CrowdNavEnv``:

- step only: the run's time less its resets, per step (``env.step`` and the loop around it, as the
  floor's time includes its loop), and its ratio to the floor's step;
- with resets: steps per second including ``env.reset``, and the ratio of time per step to the
  floor-with-resets' time per step.

Every configuration runs ``--repeats`` times, interleaved (floor, envs, floor, ...), and the best
run is kept: on a shared machine the ratios are the headline, not the absolute numbers. The clock
is the thread's CPU time by default (``--clock cpu``: waiting for a core on a loaded machine is not
counted; ``--clock wall`` for ``perf_counter``).

    python benchmarks/bench_env.py [--steps 2000] [--repeats 3] [--humans 5 10 20] [--clock cpu]

The code measured is the ``crowdnav_env`` that Python imports (the installed checkout, or the one
``PYTHONPATH`` names, e.g. a worktree of an older commit for a before/after comparison); the
results record that checkout's commit.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pyrvo

import crowdnav_env  # noqa: F401  (registers the ids)
from crowdnav_env import CrowdNavConfig
from crowdnav_env.atomic import atomic_write
from crowdnav_env.gym_env import CrowdNavEnv
from crowdnav_env.scenarios import spawn
from rgl_agent.evaluation.provenance import git_rev, machine

RESULTS = Path(__file__).resolve().parent / "results"

ACTION_TYPES = ("discrete", "continuous")
#: --clock: "cpu" (this thread's CPU time: on a shared machine the time the process waits for a
#: core is not counted) or "wall" (perf_counter)
CLOCKS = {"cpu": time.thread_time, "wall": time.perf_counter}
FRONTS = ("gym.make", "CrowdNavEnv")


def _floor_sim(cfg: CrowdNavConfig, positions: np.ndarray, radius: float, max_speed: float) -> pyrvo.RVOSimulator:
    o = cfg.orca
    params = (o.neighbor_dist, o.max_neighbors, o.time_horizon, o.time_horizon_obst)
    sim = pyrvo.RVOSimulator(cfg.time_step, *params, radius, max_speed)
    for p in positions.tolist():
        sim.add_agent(tuple(p), *params, radius, max_speed)
    return sim


def floor_run(human_num: int, steps: int, episode_steps: float | None, seed: int = 0,
              clock: Callable[[], float] = time.perf_counter) -> float:
    """Seconds per step of the bare pyrvo loop; ``episode_steps``: start a new episode (new
    simulator, humans back at their spawn) every that many steps on average (None: never)."""
    cfg = CrowdNavConfig(human_num=human_num)
    _, humans = spawn(cfg, np.random.default_rng(seed))
    radius = float(humans.radius[0]) + cfg.orca.radius_margin
    max_speed = float(humans.v_pref[0])
    start, goal, dt = humans.position.copy(), humans.goal.copy(), cfg.time_step
    # reset points at the env's cadence: step indices k * episode_steps, rounded
    resets = set()
    if episode_steps is not None:
        resets = {round(k * episode_steps) for k in range(1, int(steps / episode_steps) + 1)}
    t0 = clock()
    sim = _floor_sim(cfg, start, radius, max_speed)
    pos = start.copy()
    n = human_num
    for step in range(steps):
        if step in resets:
            sim = _floor_sim(cfg, start, radius, max_speed)
            pos = start.copy()
        d = goal - pos
        dist = np.hypot(d[:, 0], d[:, 1])
        pref = d * (np.minimum(dist, 1.0) / np.maximum(dist, 1e-9))[:, None] * max_speed
        for i, w in enumerate(pref.tolist()):
            sim.set_agent_pref_velocity(i, tuple(w))
        sim.do_step()
        vel = np.array([sim.get_agent_velocity(i).to_tuple() for i in range(n)])
        pos = pos + vel * dt
    return (clock() - t0) / steps


def env_run(human_num: int, action_type: str, front: str, steps: int, seed: int = 0,
            clock: Callable[[], float] = time.perf_counter) -> dict[str, float]:
    """One env under seeded random actions: mean step time (s, resets excluded), time per step
    with resets included (s), mean reset time (s), number of episodes ended. The clock is read
    around the whole run and around each reset only (the step time is the difference), so its
    own cost per call does not weigh on the steps."""
    if front == "gym.make":
        env = gym.make("CrowdCircle-v0", human_num=human_num, action_type=action_type)
    else:
        env = CrowdNavEnv(human_num=human_num, action_type=action_type)
    env.action_space.seed(seed)
    actions = [env.action_space.sample() for _ in range(steps)]
    env.reset(seed=seed)
    episode, reset_time, resets = seed, 0.0, 0
    t_start = clock()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            episode += 1
            t0 = clock()
            env.reset(seed=episode)
            reset_time += clock() - t0
            resets += 1
    total = clock() - t_start
    env.close()
    return {"step_s": (total - reset_time) / steps, "total_per_step_s": total / steps,
            "reset_s": reset_time / max(resets, 1), "episodes": resets}


def measure(human_num: int, steps: int, repeats: int,
            clock: Callable[[], float] = time.perf_counter) -> list[dict[str, Any]]:
    best_env: dict[tuple[str, str], dict[str, float]] = {}
    floor_plain: list[float] = []
    floor_reset: dict[str, list[float]] = {a: [] for a in ACTION_TYPES}
    for _ in range(repeats):  # interleaved; the best of the repeats is kept
        floor_plain.append(floor_run(human_num, steps, None, clock=clock))
        for action_type in ACTION_TYPES:
            runs = {front: env_run(human_num, action_type, front, steps, clock=clock) for front in FRONTS}
            for front, r in runs.items():
                key = (action_type, front)
                if key not in best_env or r["step_s"] < best_env[key]["step_s"]:
                    best_env[key] = {**r, "total_per_step_s": min(r["total_per_step_s"],
                                                                  best_env.get(key, r)["total_per_step_s"])}
            cadence = steps / max(runs["CrowdNavEnv"]["episodes"], 1)
            floor_reset[action_type].append(floor_run(human_num, steps, cadence, clock=clock))
    rows = []
    floor_step = min(floor_plain)
    for (action_type, front), r in best_env.items():
        floor_total = min(floor_reset[action_type])
        rows.append({
            "humans": human_num, "action_type": action_type, "front": front,
            "floor_step_us": floor_step * 1e6, "floor_with_resets_step_us": floor_total * 1e6,
            "env_step_us": r["step_s"] * 1e6, "env_with_resets_step_us": r["total_per_step_s"] * 1e6,
            "steps_per_s": 1.0 / r["step_s"], "steps_per_s_with_resets": 1.0 / r["total_per_step_s"],
            "reset_us": r["reset_s"] * 1e6, "mean_episode_steps": steps / max(r["episodes"], 1),
            "step_over_floor": r["step_s"] / floor_step,
            "with_resets_over_floor_with_resets": r["total_per_step_s"] / floor_total,
        })
    return rows


_CLOCK_WORDS = {"cpu": "CPU time of the benchmark's thread (`time.thread_time`)", "wall": "wall time (`perf_counter`)"}


def write(rows: list[dict[str, Any]], meta: dict[str, Any], out: Path) -> None:
    atomic_write(out / "env_speed.json", json.dumps({"meta": meta, "rows": rows}, indent=2) + "\n")
    m = meta["machine"]
    lines = [
        "# Env speed: steps per second of one env (random actions) against a bare pyrvo floor",
        "",
        f"Command: `{meta['command']}`  ",
        (f"Machine: {m['cpu']}, {m['nproc']} cores (shared; load average {meta['load_average']} at the start, "
         f"{meta['load_average_end']} at the end), Python {m['python']}  "),
        (f"Commit of the crowdnav_env measured: {meta['git']}, {meta['date']}; best of {meta['repeats']} interleaved "
         f"runs of {meta['steps']} steps; clock: {_CLOCK_WORDS[meta['clock']]}."),
        "",
        ("Floor: one pyrvo `RVOSimulator` with the same humans; per step set preferred velocities, `do_step`, read "
        "velocities, integrate. Floor with resets: the same, plus a new simulator at the env's mean episode length "
        "(column *episode*). *step / floor*: env step time (resets excluded) over the floor's step time. "
        "*with resets / floor*: time per step including resets over the floor-with-resets' time per step."),
        "",
        ("| humans | actions | front | env us/step | floor us/step | step / floor | steps/s | episode (steps) "
        "| reset us | with resets: steps/s | floor with resets us/step | with resets / floor |"),
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['humans']} | {r['action_type']} | {r['front']} | {r['env_step_us']:.1f} | {r['floor_step_us']:.1f} "
            f"| {r['step_over_floor']:.2f} | {r['steps_per_s']:,.0f} | {r['mean_episode_steps']:.1f} "
            f"| {r['reset_us']:.0f} | {r['steps_per_s_with_resets']:,.0f} | {r['floor_with_resets_step_us']:.1f} "
            f"| {r['with_resets_over_floor_with_resets']:.2f} |"
        )
    atomic_write(out / "env_speed.md", "\n".join(lines) + "\n")
    print("\n".join(lines))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2000, help="steps per run")
    ap.add_argument("--repeats", type=int, default=3, help="interleaved runs per configuration (best kept)")
    ap.add_argument("--humans", type=int, nargs="+", default=[5, 10, 20])
    ap.add_argument("--out", type=Path, default=RESULTS, help="output folder (default: benchmarks/results)")
    ap.add_argument("--clock", choices=sorted(CLOCKS), default="cpu",
                    help="cpu: this thread's CPU time (default; robust on a shared machine); wall: perf_counter")
    args = ap.parse_args(argv)
    if args.steps < 1 or args.repeats < 1:
        raise ValueError(f"--steps and --repeats must be >= 1, got {args.steps} and {args.repeats}")
    meta = {
        "command": ("python benchmarks/bench_env.py " + " ".join(argv if argv is not None else sys.argv[1:])).strip(),
        "machine": machine(), "steps": args.steps, "repeats": args.repeats, "clock": args.clock,
        "load_average": " ".join(f"{x:.1f}" for x in os.getloadavg()),
        "date": time.strftime("%Y-%m-%d"), "git": git_rev(Path(crowdnav_env.__file__).resolve().parent),
    }
    rows = []
    for n in args.humans:
        rows += measure(n, args.steps, args.repeats, CLOCKS[args.clock])
        print(f"N={n} done", flush=True)
    meta["load_average_end"] = " ".join(f"{x:.1f}" for x in os.getloadavg())
    write(rows, meta, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
