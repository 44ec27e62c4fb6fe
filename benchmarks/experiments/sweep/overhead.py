"""Overhead of crowdnav-sweep: N tiny trials on a local Ray instance against the same trials run
back to back by hand (``Trainer(config, folder).learn()`` in this process).

    python benchmarks/experiments/sweep/overhead.py --trials 4 --cpus 2

Reports the ratio sweep wall time / (sum of hand times / cores used), with cores used =
min(trials, Ray CPUs): 1.0 would be perfect scaling; above 1 is Ray's cost (start-up, worker
processes importing torch, scheduling) plus contention between the trials. The sweep time is
given with and without ``ray.init``. Writes ``overhead.json`` and ``overhead.md`` beside this file.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

from crowdnav_env.atomic import atomic_write
from rgl_agent.sweep import SweepGrid, run_sweep
from rgl_agent.sweep.ray_backend import init_ray, require_ray
from rgl_agent.training.trainer import Trainer

HERE = Path(__file__).resolve().parent
SCHEDULE = {"il_episodes": 8, "il_epochs": 2, "rl_episodes": 8, "num_envs": 2, "val_episodes": 4, "train_batches": 20,
            "batch_size": 32, "async_collection": False}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=4, help="trials (rgl-linear, seeds 0..N-1)")
    ap.add_argument("--cpus", type=int, default=os.cpu_count(), help="CPUs of the local Ray instance")
    ap.add_argument("--out", type=Path, default=HERE)
    args = ap.parse_args(argv)
    grid = SweepGrid.from_mapping({"methods": ["rgl-linear"], "seeds": list(range(args.trials)), "settings": SCHEDULE})
    trials = grid.trials()
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        hand = []
        for t in trials:
            t0 = time.perf_counter()
            Trainer(t.config, Path(tmp) / "hand" / t.name, progress=False).learn()
            hand.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        init_ray(num_cpus=args.cpus)
        t1 = time.perf_counter()
        report = run_sweep(grid, Path(tmp) / "sweep", "train")
        t2 = time.perf_counter()
        require_ray().shutdown()
    statuses = sorted({e["train"]["status"] for e in report["trials"].values()})
    if statuses != ["done"]:
        print(f"overhead: trials ended {statuses}, not all done", file=sys.stderr)
        return 1
    cores = min(args.trials, args.cpus)
    ideal = sum(hand) / cores
    result = {
        "trials": args.trials, "ray_cpus": args.cpus, "cores_used": cores, "schedule": SCHEDULE,
        "hand_s": hand, "hand_sum_s": sum(hand), "ideal_s": ideal,
        "ray_init_s": t1 - t0, "sweep_s": t2 - t1, "sweep_with_init_s": t2 - t0,
        "ratio": (t2 - t1) / ideal, "ratio_with_init": (t2 - t0) / ideal,
        "trial_wall_s_in_ray": [report["trials"][t.name]["train"]["wall_s"] for t in trials],
        "loadavg_before": load0, "loadavg_after": os.getloadavg(), "cpu_count": os.cpu_count(),
        "command": ("python benchmarks/experiments/sweep/overhead.py "
                    + " ".join(sys.argv[1:] if argv is None else argv)),
        "date": time.strftime("%Y-%m-%d"),
    }
    md = "\n".join([
        "# crowdnav-sweep overhead: local Ray against trials run back to back by hand", "",
        (f"Command: `{result['command']}` ({result['date']}; {os.cpu_count()} cores, load average before "
        f"{load0[0]:.2f}, after {result['loadavg_after'][0]:.2f})."), "",
        (f"{args.trials} tiny rgl-linear trials ({json.dumps(SCHEDULE)}), "
         f"Ray with {args.cpus} CPUs, 1 CPU per trial."), "",
        "| | s |", "|---|---|",
        f"| by hand, each | {', '.join(f'{h:.2f}' for h in hand)} |",
        f"| by hand, sum | {sum(hand):.2f} |",
        f"| ideal on {cores} cores (sum / cores) | {ideal:.2f} |",
        f"| ray.init | {t1 - t0:.2f} |",
        f"| sweep (after init) | {t2 - t1:.2f} |",
        f"| each trial inside its Ray task | {', '.join(f'{w:.2f}' for w in result['trial_wall_s_in_ray'])} |", "",
        f"Ratio sweep / ideal: **{result['ratio']:.2f}** ({result['ratio_with_init']:.2f} counting ray.init).", "",
    ])
    atomic_write(args.out / "overhead.json", json.dumps(result, indent=2) + "\n")
    atomic_write(args.out / "overhead.md", md)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
