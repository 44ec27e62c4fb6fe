"""Where the extra time goes: successful test episodes of trained checkpoints, split into detour and
slowness.

    python benchmarks/experiments/ablations/extra_time_split.py LABEL=CHECKPOINT [LABEL=CHECKPOINT ...] \
        [--episodes 500] [--out benchmarks/experiments/ablations/extra_time_split.md]

For a successful episode with navigation time T (s) and robot path length L (m), the extra time
T - T_min (T_min = 8 s: the 8 m start-goal distance at v_pref = 1 m/s) is split exactly into
  detour   = (L - 8 m) / v_pref   path beyond the straight line (side steps and back-and-forth
                                  dithering count here; reaching within the 0.3 m goal radius
                                  makes it slightly negative for a straight run),
  slowness = T - L / v_pref       time not spent moving at full speed along the path.
Also: the time until the robot first passes the midpoint of the start-goal line (its progress
projected on that line; 4 s at least) and the time after it, the fraction of steps slower than
0.5 v_pref, and of steps with the stop action. For the timeouts: the median distance to the goal
at the end and the mean speed over the last 10 s. Greedy actions, the benchmark's test seeds (or
``--split val``), one process (torch threads 1).
"""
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


def split(path: str, episodes: int, seeds: str = "test") -> dict[str, float]:
    policy = load_policy(path)
    cfg = policy.config
    summary, eps = greedy_episodes(policy, benchmark_seeds(seeds)[:episodes], cfg)
    v, dt, t_min = cfg.robot_v_pref, cfg.time_step, minimum_time(cfg)
    ok = [e for e in eps if e.event == "success"]
    t = np.array([e.steps * dt for e in ok])
    length, first_half, slow_steps, stop_steps, steps = [], [], 0, 0, 0
    for e in ok:
        p = np.stack([o["robot"][:2] for o in e.obs]).astype(np.float64)
        start, goal = p[0], e.obs[0]["robot"][5:7].astype(np.float64)
        axis = (goal - start) / np.linalg.norm(goal - start)
        first_half.append(int(np.argmax((p - start) @ axis >= 0.5 * np.linalg.norm(goal - start))) * dt)
        seg = np.hypot(*np.diff(p, axis=0).T)
        length.append(seg.sum())
        slow_steps += int((seg / dt < 0.5 * v).sum())
        stop_steps += sum(int(a) == 0 for a in e.actions)
        steps += e.steps
    length = np.array(length)
    half = float(np.mean(first_half))
    late = [e for e in eps if e.event == "timeout"]
    end_dist = [float(np.hypot(*(e.obs[-1]["robot"][:2] - e.obs[0]["robot"][5:7]))) for e in late]
    last = round(10.0 / dt)
    end_speed = [float(np.hypot(*np.diff(np.stack([o["robot"][:2] for o in e.obs[-last - 1:]]), axis=0).T).mean() / dt)
                 for e in late]
    return {"success": summary["success"], "collision": summary["collision"], "extra_time": float(t.mean() - t_min),
            "first_half_s": half, "second_half_s": float(t.mean() - half),
            "detour_s": float((length.mean() - t_min * v) / v), "slowness_s": float(t.mean() - length.mean() / v),
            "path_m": float(length.mean()), "slow_step_frac": slow_steps / steps, "stop_frac": stop_steps / steps,
            "timeout": summary["timeout"], "timeout_end_dist_m": float(np.median(end_dist)) if late else float("nan"),
            "timeout_end_speed": float(np.mean(end_speed)) if late else float("nan")}


def main() -> None:
    ap = checkpoint_parser(__file__)
    a = ap.parse_args()
    torch.set_num_threads(1)
    rows = []
    t0 = time.time()
    for label, path in parse_checkpoints(ap, a.runs):
        r = split(path, a.episodes, a.split)
        rows.append(f"| {label} | {r['success']:.3f} | {r['collision']:.3f} | {r['extra_time']:.2f} | "
                    f"{r['detour_s']:.2f} | {r['slowness_s']:.2f} | {r['first_half_s']:.2f} | "
                    f"{r['second_half_s']:.2f} | {r['path_m']:.2f} | {r['slow_step_frac']:.3f} | "
                    f"{r['stop_frac']:.3f} | {r['timeout']:.3f} | {r['timeout_end_dist_m']:.2f} | "
                    f"{r['timeout_end_speed']:.2f} |")
        print(rows[-1], flush=True)
    write_report(a.out, f"Where the extra time goes ({a.episodes} {a.split} seeds, successful episodes; "
                 "and where the timeouts end)",
                 __file__, t0,
                 "extra time = detour + slowness (exactly): detour = (path length - 8 m) / v_pref, "
                 "slowness = time - path length / v_pref "
                 "(`extra_time_split.py` docstring). First / second half: time until the robot first passes "
                 "the midpoint of the start-goal line, and after it (4 s each at least).",
                 ["run", "success", "collision", "extra time (s)", "detour (s)", "slowness (s)", "first half (s)",
                  "second half (s)", "path (m)", "steps < 0.5 v_pref", "stop actions", "timeout",
                  "timeouts: end distance to goal (m)",
                  "timeouts: speed, last 10 s (m/s)"], rows)


if __name__ == "__main__":
    main()
