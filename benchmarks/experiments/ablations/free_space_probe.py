"""How well does a trained value network drive where no human is in the way? Two probes.

    python benchmarks/experiments/ablations/free_space_probe.py LABEL=CHECKPOINT [LABEL=CHECKPOINT ...] \
        [--episodes 100] [--clearance 3.0] [--out benchmarks/experiments/ablations/free_space_probe.md]

1. Empty world: the benchmark's episode with no humans at all (``human_num=0``; the start (0, -4),
   the goal (0, 4), so one deterministic episode). The best policy drives straight at v_pref: 8 m
   in 8 s, i.e. extra time -0.25 s (the episode ends when the robot is within its 0.3 m radius of
   the goal: 7.7 m, 31 steps of 0.25 s). Anything above that is the value network's own error:
   there is nothing to avoid. The humans' slots are all masked, which no training state had (every
   training episode has 5 humans), so this probe is out of distribution for every method alike.
2. Free steps of the test episodes (in distribution): the steps of greedy test episodes at which
   every human is more than ``--clearance`` m from the robot (centre to centre, minus both radii),
   so no collision is possible for at least (clearance / 2 m/s) s at the two agents' top speeds.
   On those steps: the mean speed of the action taken (m/s; v_pref = 1), its mean angle from the
   straight line to the goal (degrees), and the fraction of free steps that are not "full speed
   within one heading bin (22.5 degrees) of the goal direction". A policy may have a reason to
   leave the straight line early (a crossing it foresees), so this is a description, not a
   verdict. The same speed and angle are given for the other steps (some human within the
   clearance: where the robot interacts).

Greedy actions, one process, torch threads 1.
"""
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from diagnostics import checkpoint_parser, greedy_episodes, parse_checkpoints, write_report  # noqa: E402

from crowdnav_env import benchmark_seeds  # noqa: E402
from crowdnav_env.metrics import minimum_time  # noqa: E402
from rgl_agent.policies import load_policy  # noqa: E402

HEADING_BIN_DEG = 22.5  # 16 headings of the 81-action set


def empty_world(policy) -> dict[str, float]:
    """One episode without humans: extra time (s), path length (m), mean heading error (deg)."""
    cfg = dataclasses.replace(policy.config, human_num=0)
    summary, eps = greedy_episodes(policy, benchmark_seeds("test")[:1], cfg, num_envs=1)
    e = eps[0]
    p = np.stack([o["robot"][:2] for o in e.obs]).astype(np.float64)
    goal = e.obs[0]["robot"][5:7].astype(np.float64)
    errs = [_angle_deg(p[t + 1] - p[t], goal - p[t]) for t in range(e.steps)]
    return {"event": e.event, "extra_time": e.steps * cfg.time_step - minimum_time(cfg),
            "path_m": float(np.hypot(*np.diff(p, axis=0).T).sum()), "heading_err_deg": float(np.mean(errs))}


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    if na < 1e-9 or nb < 1e-9:
        return 180.0  # standing still counts as pointing away
    return float(np.degrees(np.arccos(np.clip(a @ b / (na * nb), -1.0, 1.0))))


def free_steps(policy, episodes: int, clearance: float, split: str) -> dict[str, float]:
    cfg = policy.config
    summary, eps = greedy_episodes(policy, benchmark_seeds(split)[:episodes], cfg)
    speed, err, straight = {True: [], False: []}, {True: [], False: []}, 0
    for e in eps:
        for t in range(e.steps):
            o, nxt = e.obs[t], e.obs[t + 1]
            r = o["robot"].astype(np.float64)
            real = o["mask"] > 0.5
            hum = o["humans"][real].astype(np.float64)
            gaps = np.hypot(hum[:, 0] - r[0], hum[:, 1] - r[1]) - hum[:, 4] - r[4]
            free = not (len(gaps) and gaps.min() <= clearance)
            v = nxt["robot"][2:4].astype(np.float64)  # holonomic: the velocity of the action taken
            s = float(np.hypot(*v))
            a = _angle_deg(v, r[5:7] - r[0:2])
            speed[free].append(s)
            err[free].append(a)
            straight += int(free and s >= cfg.robot_v_pref - 1e-6 and a <= HEADING_BIN_DEG + 1e-6)
    n, n_near = len(speed[True]), len(speed[False])
    mean = lambda xs: float(np.mean(xs)) if xs else float("nan")  # noqa: E731
    return {"success": summary["success"], "extra_time": summary["extra_time"], "free_frac": n / (n + n_near),
            "free_speed": mean(speed[True]), "free_heading_err_deg": mean(err[True]),
            "free_not_straight": 1.0 - straight / n if n else float("nan"),
            "near_speed": mean(speed[False]), "near_heading_err_deg": mean(err[False])}


def main() -> None:
    ap = checkpoint_parser(__file__)
    ap.set_defaults(episodes=100)
    ap.add_argument("--clearance", type=float, default=3.0,
                    help="free step: every human farther than this (m, surface to surface)")
    a = ap.parse_args()
    if not a.clearance > 0:
        ap.error(f"--clearance must be > 0 m, got {a.clearance}")
    torch.set_num_threads(1)
    rows = []
    t0 = time.time()
    for label, path in parse_checkpoints(ap, a.runs):
        policy = load_policy(path)
        if policy.config.kinematics != "holonomic":
            ap.error(f"{label}: the probe reads the action from the robot's velocity (holonomic robots only)")
        w = empty_world(policy)
        f = free_steps(policy, a.episodes, a.clearance, a.split)
        rows.append(f"| {label} | {w['event']} | {w['extra_time']:.2f} | {w['path_m']:.2f} | "
                    f"{w['heading_err_deg']:.1f} | "
                    f"{f['success']:.3f} | {f['extra_time']:.2f} | {f['free_frac']:.3f} | {f['free_speed']:.3f} | "
                    f"{f['free_heading_err_deg']:.1f} | {f['free_not_straight']:.3f} | {f['near_speed']:.3f} | "
                    f"{f['near_heading_err_deg']:.1f} |")
        print(rows[-1], flush=True)
    write_report(a.out, f"Driving where no human is in the way (empty world; free steps of {a.episodes} {a.split} "
                 f"episodes, clearance {a.clearance:g} m)", __file__, t0,
                 "Empty world: no humans, one deterministic episode; the straight run at v_pref has extra time -0.25 s "
                 "and a 7.75 m path. Free steps: steps at which every human is more than the clearance away (surface "
                 "to surface); speed (m/s, v_pref = 1) and angle from the goal direction of the action taken, and the "
                 "fraction of free steps that are not full speed within 22.5 degrees of the goal direction; near "
                 "steps: the other steps "
                 "(`free_space_probe.py` docstring).",
                 ["run", "empty world: event", "empty world: extra time (s)", "empty world: path (m)",
                  "empty world: heading error (deg)", "test: success", "test: extra time (s)", "free steps (fraction)",
                  "free steps: speed (m/s)", "free steps: angle from goal (deg)",
                  "free steps: not straight at full speed",
                  "near steps: speed (m/s)", "near steps: angle from goal (deg)"], rows)


if __name__ == "__main__":
    main()
