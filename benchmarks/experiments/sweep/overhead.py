"""Overhead of crowdnav-sweep: N tiny trials on a local Ray instance against the same trials run
back to back by hand, measured two ways in one process:

- in process (the strict baseline): ``Trainer(config, folder).learn()`` here, one trial after the
  other; this process imported torch and the agent before the clock starts, and its first trial
  pays torch's one-off import of ``torch._dynamo`` (at the first optimiser) once for all;
- as commands (the literal baseline, what running them by hand means for a user): one
  ``crowdnav-train`` process per trial (``python -m rgl_agent.training.cli``, what the entry point
  runs, with the options :func:`rgl_agent.sweep.commands.train_argv` builds), each paying its own
  interpreter start and imports.

    python benchmarks/experiments/sweep/overhead.py --trials 8 --cpus 2 --out /tmp/sweep_overhead

Reports, for each baseline, the ratio sweep wall time / (sum of hand times / cores used), with
cores used = min(trials, Ray CPUs), with and without ``ray.init``: 1.0 would be perfect scaling.
The sweep starts its Ray instance as ``crowdnav-sweep`` does
(:func:`~rgl_agent.sweep.ray_backend.init_ray`). Every run trains the same policies (checked: the
final policy files are compared byte for byte). Writes ``<stem>.json`` and ``<stem>.md`` under
``--out`` (default beside this file).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import rgl_agent
from crowdnav_env.atomic import atomic_write
from rgl_agent.evaluation.provenance import git_rev, machine_line
from rgl_agent.sweep import SweepGrid, Trial, run_sweep
from rgl_agent.sweep.commands import train_argv
from rgl_agent.sweep.ray_backend import init_ray, require_ray
from rgl_agent.training.trainer import Trainer

HERE = Path(__file__).resolve().parent
#: the checkout whose rgl_agent this script imported: the crowdnav-train processes import the same
PACKAGE_ROOT = Path(rgl_agent.__file__).resolve().parents[1]
SCHEDULE = {"il_episodes": 8, "il_epochs": 2, "rl_episodes": 8, "num_envs": 2, "val_episodes": 4, "train_batches": 20,
            "batch_size": 32, "async_collection": False}
#: the literal baseline's program: the interpreter running this script, on the crowdnav-train module
TRAIN_PROGRAM = [sys.executable, "-m", "rgl_agent.training.cli"]


def hand_in_process(trials: list[Trial], root: Path) -> list[float]:
    """Wall seconds of each trial trained here, back to back."""
    walls = []
    for t in trials:
        t0 = time.perf_counter()
        Trainer(t.config, root / t.name, progress=False).learn()
        walls.append(time.perf_counter() - t0)
    return walls


def command_env() -> dict[str, str]:
    """This environment with :data:`PACKAGE_ROOT` first on PYTHONPATH (the same package as here)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(PACKAGE_ROOT), *filter(None, [env.get("PYTHONPATH")])])
    return env


def hand_commands(trials: list[Trial], root: Path) -> list[float]:
    """Wall seconds of each trial's ``crowdnav-train`` process (start to exit), back to back."""
    walls, env = [], command_env()
    root.mkdir(parents=True, exist_ok=True)
    for t in trials:
        t0 = time.perf_counter()
        r = subprocess.run([*TRAIN_PROGRAM, *train_argv(t, root / t.name)], env=env, cwd=root,
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, check=False)
        walls.append(time.perf_counter() - t0)
        if r.returncode != 0:
            raise RuntimeError(f"crowdnav-train for {t.name} exited {r.returncode}: {r.stderr.strip()[-2000:]}")
    return walls


def ray_sweep(grid: SweepGrid, out: Path, cpus: int) -> dict[str, Any]:
    """One sweep on a new local Ray instance: seconds of ray.init and of the sweep after it, and
    each trial's wall seconds inside its Ray task."""
    t0 = time.perf_counter()
    init_ray(num_cpus=cpus)
    t1 = time.perf_counter()
    try:
        report = run_sweep(grid, out, "train")
        t2 = time.perf_counter()
    finally:
        require_ray().shutdown()
    statuses = sorted({e["train"]["status"] for e in report["trials"].values()})
    if statuses != ["done"]:
        raise RuntimeError(f"sweep trials ended {statuses}, not all done: {report['failed']}")
    return {"ray_init_s": t1 - t0, "sweep_s": t2 - t1, "sweep_with_init_s": t2 - t0,
            "trial_wall_s_in_ray": [report["trials"][t.name]["train"]["wall_s"] for t in grid.trials()]}


def same_policies(trials: list[Trial], roots: list[Path]) -> bool:
    """Whether every run of each trial under ``roots`` wrote the same final policy file."""
    return all(len({(r / t.name / "final.safetensors").read_bytes() for r in roots}) == 1 for t in trials)


def ratios(sweep: dict[str, Any], ideals: dict[str, float]) -> dict[str, float]:
    """sweep / ideal and (sweep + ray.init) / ideal against each baseline's ideal."""
    out = {}
    for name, ideal in ideals.items():
        out[f"ratio_{name}"] = sweep["sweep_s"] / ideal
        out[f"ratio_{name}_with_init"] = sweep["sweep_with_init_s"] / ideal
    return out


def _s(values: list[float]) -> str:
    return ", ".join(f"{v:.2f}" for v in values)


def markdown(result: dict[str, Any]) -> str:
    """The result as the markdown report (every number also in the JSON)."""
    cores = result["cores_used"]
    lines = [
        "# crowdnav-sweep overhead: local Ray against the same trials run back to back by hand", "",
        (f"Command: `{result['command']}` ({result['date']}; {result['machine']}; git {result['git']}; load average "
         f"before {result['loadavg_before'][0]:.2f}, after {result['loadavg_after'][0]:.2f})."), "",
        (f"{result['trials']} tiny rgl-linear trials ({json.dumps(result['schedule'])}), Ray with "
         f"{result['ray_cpus']} CPUs, 1 CPU per trial. The strict baseline trains them in the measuring process "
         "(torch and the agent already imported); the literal one runs one `crowdnav-train` process per trial, "
         "each starting its interpreter and imports."), "",
        "| | s |", "|---|---|",
        f"| by hand in process, each | {_s(result['hand_in_process_s'])} |",
        f"| by hand in process, sum | {sum(result['hand_in_process_s']):.2f} |",
        f"| by hand as crowdnav-train commands, each | {_s(result['hand_commands_s'])} |",
        f"| by hand as crowdnav-train commands, sum | {sum(result['hand_commands_s']):.2f} |",
        f"| ideal on {cores} cores, strict (in-process sum / {cores}) | {result['ideal_strict_s']:.2f} |",
        f"| ideal on {cores} cores, literal (commands sum / {cores}) | {result['ideal_literal_s']:.2f} |",
    ]
    sweep = result["sweep"]
    lines += [f"| sweep: ray.init | {sweep['ray_init_s']:.2f} |",
              f"| sweep: after init | {sweep['sweep_s']:.2f} |",
              f"| sweep: each trial inside its Ray task | {_s(sweep['trial_wall_s_in_ray'])} |",
              "", "| strict ratio | strict, with ray.init | literal ratio | literal, with ray.init |",
              "|---|---|---|---|",
              (f"| **{sweep['ratio_strict']:.2f}** | {sweep['ratio_strict_with_init']:.2f} | "
               f"**{sweep['ratio_literal']:.2f}** | {sweep['ratio_literal_with_init']:.2f} |"),
              "", f"Every run trained the same final policies: {result['same_policies']}.", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=8, help="trials (rgl-linear, seeds 0..N-1)")
    ap.add_argument("--cpus", type=int, default=os.cpu_count(), help="CPUs of the local Ray instance")
    ap.add_argument("--out", type=Path, default=HERE, help="folder of the report files")
    ap.add_argument("--stem", default="overhead", help="report file names: <stem>.json and <stem>.md")
    args = ap.parse_args(argv)
    if args.trials < 1 or args.cpus < 1:
        ap.error(f"--trials and --cpus must be >= 1, got {args.trials} and {args.cpus}")
    grid = SweepGrid.from_mapping({"methods": ["rgl-linear"], "seeds": list(range(args.trials)), "settings": SCHEDULE})
    trials = grid.trials()
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        in_process = hand_in_process(trials, root / "in_process")
        commands = hand_commands(trials, root / "commands")
        sweep = ray_sweep(grid, root / "sweep", args.cpus)
        same = same_policies(trials, [root / "in_process", root / "commands", root / "sweep"])
    cores = min(args.trials, args.cpus)
    ideals = {"strict": sum(in_process) / cores, "literal": sum(commands) / cores}
    result = {
        "trials": args.trials, "ray_cpus": args.cpus, "cores_used": cores, "schedule": SCHEDULE,
        "hand_in_process_s": in_process, "hand_commands_s": commands,
        "ideal_strict_s": ideals["strict"], "ideal_literal_s": ideals["literal"],
        "train_command": " ".join([*TRAIN_PROGRAM, *train_argv(trials[0], "<run folder>")]),
        "sweep": {**sweep, **ratios(sweep, ideals)}, "same_policies": same,
        "loadavg_before": load0, "loadavg_after": os.getloadavg(), "cpu_count": os.cpu_count(),
        "machine": machine_line(), "git": git_rev(HERE),
        "command": ("python benchmarks/experiments/sweep/overhead.py "
                    + " ".join(sys.argv[1:] if argv is None else argv)),
        "date": time.strftime("%Y-%m-%d"),
    }
    md = markdown(result)
    args.out.mkdir(parents=True, exist_ok=True)
    atomic_write(args.out / f"{args.stem}.json", json.dumps(result, indent=2) + "\n")
    atomic_write(args.out / f"{args.stem}.md", md)
    print(md)
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
