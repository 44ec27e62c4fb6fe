"""Make the README gallery in docs/gallery/ from the shipped checkpoints:

- ``mp_rgl_crossing.gif``: MP-RGL-Multistep crossing the crowd (relation graph, predicted
  humans along the chosen plan, the value heatmap of every decision);
- ``value_heatmap_d1_vs_d2.png``: one decision with its value heatmaps for planning depth 1 and 2
  (the paper's Figure 3);
- ``mp_rgl_trajectory.png``: the same episode as a trajectory plot;
- ``gallery.json``: which checkpoint, episode seed and decision step each picture shows.

Run: ``python examples/make_gallery.py`` (a few seconds on a CPU). ``--untrained`` draws the
same pictures with untrained weights (to try the script without checkpoints); without it, a
missing checkpoint is an error, never a silent fallback.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from crowdnav_env import benchmark_seeds
from rgl_agent.viz import CheckpointError, decision_values, load_for_render, render_episode, render_heatmap, run_episode

ROOT = Path(__file__).resolve().parents[1]


def pick_episode(policy, env, seeds, max_steps):
    """The seed (of ``seeds``) whose episode ends in success with the closest approach to a human
    (the most crowd interaction); the first seed when none succeeds."""
    best, best_gap = None, np.inf
    for seed in seeds:
        ep = run_episode(env, policy, int(seed), explain=False, max_steps=max_steps)
        gap = min(info["min_dist"] for info in ep.infos)
        if ep.event == "success" and gap < best_gap:
            best, best_gap = int(seed), gap
    return int(seeds[0]) if best is None else best


def pick_decision(policy, env, seed, max_steps):
    """The decision step where depth 1 and depth 2 choose different actions with a human
    nearest to the robot; else the step with the nearest human."""
    ep = run_episode(env, policy, seed, explain=False, max_steps=max_steps)
    steps = range(len(ep.actions))
    nearest = []
    for t in steps:
        s = ep.scenes[t]
        gaps = np.hypot(*(s.human_position - s.robot_position[0]).T) - s.human_radius - s.robot_radius[0]
        nearest.append(float(gaps.min()) if gaps.size else np.inf)
    differ = [t for t in steps
              if decision_values(policy, ep.observations[t], 1)[1] != decision_values(policy, ep.observations[t], 2)[1]]
    pool = differ or list(steps)
    return min(pool, key=lambda t: nearest[t]), bool(differ)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=ROOT / "docs" / "gallery")
    p.add_argument("--method", default="mp-rgl-multistep")
    p.add_argument("--train-seed", type=int, default=None, help="which shipped checkpoint (default: the lowest seed)")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--checkpoint", default=None, help="a policy file instead of the shipped checkpoint")
    src.add_argument("--untrained", action="store_true", help="untrained weights (try the script without checkpoints)")
    p.add_argument("--seed", type=int, default=None, help="episode seed (default: picked from the first test seeds)")
    p.add_argument("--search", type=int, default=10, help="how many test seeds to pick the episode from")
    p.add_argument("--size", type=int, default=400, help="GIF frame height in pixels")
    p.add_argument("--max-steps", type=int, default=None)
    args = p.parse_args(argv)
    try:
        policy, env = load_for_render(args.method, args.checkpoint, args.untrained, args.train_seed)
    except CheckpointError as exc:
        print(f"make_gallery: {exc}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    seed = (args.seed if args.seed is not None
            else pick_episode(policy, env, benchmark_seeds("test")[: args.search], args.max_steps))
    gif = render_episode(policy, env, seed, args.out / "mp_rgl_crossing.gif", size=args.size, max_steps=args.max_steps)
    traj = render_episode(policy, env, seed, args.out / "mp_rgl_trajectory.png", kind="trajectory",
                          max_steps=args.max_steps)
    step, differ = pick_decision(policy, env, seed, args.max_steps)
    heat = render_heatmap(policy, env, seed, args.out / "value_heatmap_d1_vs_d2.png", step=step, depths=[1, 2],
                          size=360, zoom=3.5)
    train_seed = args.train_seed
    if train_seed is None and not (args.untrained or args.checkpoint):
        from rgl_agent.pretrained import available

        train_seed = (available().get(args.method) or [None])[0]  # what load_pretrained(seed=None) picks
    record = {
        "method": policy.method,
        "weights": ("untrained" if args.untrained
                    else (args.checkpoint or f"load_pretrained({args.method!r}, seed={train_seed})")),
        "episode_seed": seed,
        "heatmap_step": step,
        "depths_choose_differently": differ,
        "files": [str(Path(x).name) for x in (gif, traj, heat)],
    }
    (args.out / "gallery.json").write_text(json.dumps(record, indent=2) + "\n")
    for x in (gif, traj, heat):
        print(x)
    return 0


if __name__ == "__main__":
    sys.exit(main())
