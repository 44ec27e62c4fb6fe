"""The ORCA robot on the worlds with static obstacles: success / collision / timeout per world and
safety margin, on the first 100 test seeds (``crowdnav_env.benchmark_seeds("test")[:100]``).

Run from the repository root: ``python benchmarks/orca_obstacles.py [--seeds 100]
[--out FILE.md]``.
Prints one markdown table; ``--out`` also writes it (and a .json of the summaries next to it).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from crowdnav_env import ENV_IDS, benchmark_seeds
from crowdnav_env.atomic import atomic_write
from rgl_agent.evaluation import PolicySpec, evaluate

WORLDS = ("CrowdCorridor-v0", "CrowdDoorway-v0", "CrowdObstacles-v0")
MARGINS = (0.0, 0.2)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seeds", type=int, default=100, help="how many test seeds (from 1000)")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--out", type=Path, default=None, help="markdown file to write (json next to it)")
    args = parser.parse_args()
    seeds = benchmark_seeds("test")[: args.seeds]
    rows, summaries = [], {}
    for world in WORLDS:
        for margin in MARGINS:
            spec = PolicySpec("orca", policy_kwargs={"safety_margin": margin},
                              env_overrides={"action_type": "continuous"})
            t0 = time.perf_counter()
            s = evaluate(spec, seeds, dict(ENV_IDS[world]), workers=args.workers).summary
            summaries[f"{world} margin {margin}"] = s
            rows.append(f"| {world} | {margin} | {s['success']:.2f} | {s['collision']:.2f} | "
                        f"{s['timeout']:.2f} | {time.perf_counter() - t0:.1f} |")
            print(rows[-1], flush=True)
    table = "\n".join([f"ORCA robot, {len(seeds)} test seeds ({seeds[0]}..{seeds[-1]}), continuous actions", "",
                       "| world | safety margin (m) | success | collision | timeout | wall s |",
                       "|---|---|---|---|---|---|", *rows, ""])
    print(table)
    if args.out is not None:
        atomic_write(args.out, table.encode())
        atomic_write(args.out.with_suffix(".json"), json.dumps(summaries, indent=1, sort_keys=True).encode())


if __name__ == "__main__":
    main()
