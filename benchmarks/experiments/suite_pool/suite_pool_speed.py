"""How long the generalisation suite takes: one worker pool per world against one pool for the
whole suite, and the per-world cost of each shipped method, to size the full 500-episode suite.

``ab``: runs ``crowdnav-bench --suite generalisation`` (default ``--episodes 20 --methods orca
rgl-linear mp-rgl-rc``) alternately from a baseline checkout (a commit before the one pool; one
pool per world) and from this checkout, ``--rounds`` times each (A B A B ...: the machine's
other load hits both alike), recording wall time, the CPU time of the command's whole process tree
(sampled every 0.2 s, so a worker's last fraction of a second before it exits can be missed) and
the load average, and checks that both write the same ``suite.json`` rows.

``rates``: one chunk (25 episodes, the suite's unit of work) of each method's lowest shipped
training seed in every world, in this process (one torch thread, one core): episodes per CPU
second per (method, world), and from them the core-hours of the full suite (every shipped
policy x 10 worlds x ``--full-episodes`` episodes).

    python benchmarks/experiments/suite_pool/suite_pool_speed.py ab --baseline /tmp/base --rounds 2
    python benchmarks/experiments/suite_pool/suite_pool_speed.py rates

Outputs (atomically) beside this script: ``suite_pool_ab.{json,md}``, ``suite_rates.{json,md}``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Sequence

from crowdnav_env import benchmark_seeds
from crowdnav_env.atomic import atomic_write
from rgl_agent.cli_common import ArgumentParser, CLIError, int_at_least, run, writable_dir
from rgl_agent.evaluation import CHUNK, PolicySpec, evaluate_specs
from rgl_agent.evaluation.cli import ORCA_ENV, pretrained_seeds, shipped_methods
from rgl_agent.evaluation.provenance import git_rev, machine_line
from rgl_agent.evaluation.suite import GENERALISATION

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[2]
PROG = "python benchmarks/experiments/suite_pool/suite_pool_speed.py"
ENTRY = "import sys; from rgl_agent.evaluation.cli import main; raise SystemExit(main())"


def tree_cpu_s(proc: subprocess.Popen, poll_s: float = 0.2) -> tuple[float, float]:
    """Wait for ``proc``; (wall s, CPU s of it and every descendant). Each process's CPU is its
    last sampled user + system time (its reaped children's included), summed over processes."""
    import psutil

    root = psutil.Process(proc.pid)
    last: dict[int, float] = {}
    t0 = time.perf_counter()
    while proc.poll() is None:
        try:
            family = [root, *root.children(recursive=True)]
        except psutil.NoSuchProcess:
            break
        for p in family:
            try:
                t = p.cpu_times()
                last[p.pid] = t.user + t.system
            except psutil.Error:
                pass
        time.sleep(poll_s)
    return time.perf_counter() - t0, sum(last.values())


def bench_once(root: Path, argv: list[str], out: Path) -> dict[str, Any]:
    """One run of the command from checkout ``root``: wall, tree CPU, load averages, its rows."""
    env = {**os.environ, "PYTHONPATH": str(root)}
    load_before = os.getloadavg()
    proc = subprocess.Popen([sys.executable, "-c", ENTRY, *argv, "--out", str(out)], cwd=root, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall, cpu = tree_cpu_s(proc)
    err = proc.stderr.read() if proc.stderr else ""
    if proc.returncode != 0:
        raise RuntimeError(f"{root}: crowdnav-bench failed ({proc.returncode}): {err.strip()[-500:]}")
    rows = json.loads((out / "suite.json").read_text())["rows"]
    return {"wall_s": wall, "cpu_s": cpu, "load_before": load_before, "load_after": os.getloadavg(),
            "rows_json": json.dumps(rows, sort_keys=True)}


def ab(baseline: Path, rounds: int, bench_args: list[str]) -> dict[str, Any]:
    runs: dict[str, list[dict[str, Any]]] = {"per_world_pools": [], "one_pool": []}
    roots = {"per_world_pools": baseline, "one_pool": ROOT}
    with tempfile.TemporaryDirectory(prefix="suite-pool-") as tmp:
        for r in range(rounds):
            for name in ("per_world_pools", "one_pool"):
                print(f"{PROG}: round {r + 1}/{rounds}: {name}", file=sys.stderr, flush=True)
                runs[name].append(bench_once(roots[name], bench_args, Path(tmp) / f"{name}-{r}"))
    rows = {run_["rows_json"] for group in runs.values() for run_ in group}
    for group in runs.values():
        for run_ in group:
            run_.pop("rows_json")
    wall = {k: [x["wall_s"] for x in v] for k, v in runs.items()}
    cpu = {k: [x["cpu_s"] for x in v] for k, v in runs.items()}
    ratio = [a / b for a, b in zip(wall["per_world_pools"], wall["one_pool"])]
    return {"bench_args": bench_args, "baseline": str(baseline), "baseline_git": git_rev(baseline),
            "runs": runs, "wall_ratio_per_round": ratio, "cpu_s": cpu, "identical_rows": len(rows) == 1}


def ab_markdown(doc: dict[str, Any]) -> str:
    lines = ["# The suite: one pool per world (A) against one pool for the suite (B)", "",
             f"Command: `{doc['command']}`  ", f"Machine: {doc['machine']}; commit {doc['git']} (B), baseline "
             f"{doc['baseline_git']} (A); crowdnav-bench {' '.join(doc['bench_args'])}.", "",
             "| round | A wall (s) | B wall (s) | A / B | A CPU (s) | B CPU (s) | load avg (1 min) before A, B |",
             "|---|---|---|---|---|---|---|"]
    a, b = doc["runs"]["per_world_pools"], doc["runs"]["one_pool"]
    for r, (x, y) in enumerate(zip(a, b)):
        lines.append(f"| {r + 1} | {x['wall_s']:.0f} | {y['wall_s']:.0f} | {x['wall_s'] / y['wall_s']:.2f} | "
                     f"{x['cpu_s']:.0f} | {y['cpu_s']:.0f} | {x['load_before'][0]:.1f}, {y['load_before'][0]:.1f} |")
    lines += ["", f"suite.json rows identical in every run: {doc['identical_rows']}.", ""]
    return "\n".join(lines)


def rates(full_episodes: int) -> dict[str, Any]:
    """One chunk per (method, world) in this process; CPU s per episode and the full suite's cost."""
    import torch

    torch.set_num_threads(1)
    seeds = benchmark_seeds("test")[:CHUNK]
    methods = shipped_methods()
    cells: dict[str, dict[str, dict[str, float]]] = {}
    for method in methods:
        spec = (PolicySpec("orca", env_overrides=ORCA_ENV) if method == "orca"
                else PolicySpec(method, train_seed=pretrained_seeds(method)[0]))
        for world in GENERALISATION:
            wall0, cpu0 = time.perf_counter(), time.process_time()
            evaluate_specs([spec], world.env_kwargs(), seeds, workers=1)
            wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
            cells.setdefault(method, {})[world.name] = {"wall_s": wall, "cpu_s": cpu,
                                                        "episodes_per_cpu_s": len(seeds) / cpu}
            print(f"{PROG}: {method} in {world.name}: {len(seeds) / cpu:.2f} episodes per CPU s", file=sys.stderr,
                  flush=True)
    # every shipped policy: ORCA at the two margins the suite reports, each learned method's seeds
    policies = {m: (2 if m == "orca" else len(pretrained_seeds(m))) for m in methods}
    core_s = {m: policies[m] * full_episodes * sum(c["cpu_s"] / len(seeds) for c in cells[m].values())
              for m in methods}
    return {"episodes_per_cell": len(seeds), "cells": cells, "policies": policies, "full_episodes": full_episodes,
            "core_hours": {m: s / 3600 for m, s in core_s.items()}, "core_hours_total": sum(core_s.values()) / 3600}


def rates_markdown(doc: dict[str, Any]) -> str:
    names = [w.name for w in GENERALISATION]
    lines = ["# Episodes per CPU second of each shipped method in each suite world", "",
             f"Command: `{doc['command']}`  ", f"Machine: {doc['machine']}; commit {doc['git']}; one process, one "
             f"torch thread, {doc['episodes_per_cell']} episodes (one lock-step chunk) per cell, the lowest shipped "
             "training seed.", "", "| method | " + " | ".join(names) + " | policies | core-hours, full suite |",
             "|---|" + "---|" * (len(names) + 2)]
    for method, by_world in doc["cells"].items():
        cells = [f"{by_world[n]['episodes_per_cpu_s']:.2f}" for n in names]
        lines.append(f"| {method} | " + " | ".join(cells) + f" | {doc['policies'][method]} | "
                     f"{doc['core_hours'][method]:.1f} |")
    lines += ["", f"Full suite ({doc['full_episodes']} episodes per world, every shipped policy, 10 worlds): "
              f"{doc['core_hours_total']:.1f} core-hours of CPU time (on this loaded machine; an idle core is "
              "faster).", ""]
    return "\n".join(lines)


def _body(argv: Sequence[str] | None) -> int:
    ap = ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="mode", required=True)
    p_ab = sub.add_parser("ab", help="per-world pools (baseline checkout) against one pool (this checkout)")
    p_ab.add_argument("--baseline", type=Path, required=True, help="a checkout of a commit before the one pool")
    p_ab.add_argument("--rounds", type=int_at_least(1), default=2)
    p_ab.add_argument("--episodes", type=int_at_least(1), default=20)
    p_ab.add_argument("--methods", nargs="+", default=["orca", "rgl-linear", "mp-rgl-rc"])
    p_ab.add_argument("--workers", type=int_at_least(1), default=os.cpu_count() or 1)
    p_rates = sub.add_parser("rates", help="episodes per CPU second per method and world; full-suite core-hours")
    p_rates.add_argument("--full-episodes", type=int_at_least(1), default=500)
    ap.add_argument("--out", type=Path, default=HERE, help="output folder (default: this script's)")
    args = ap.parse_args(argv)
    out = writable_dir(args.out)
    meta = {"command": f"{PROG} " + " ".join(sys.argv[1:] if argv is None else argv), "machine": machine_line(),
            "git": git_rev(ROOT)}
    if args.mode == "ab":
        if not (args.baseline / "rgl_agent" / "evaluation" / "cli.py").is_file():
            raise CLIError(f"--baseline {args.baseline}: not a checkout of this project (no rgl_agent/evaluation)")
        bench_args = ["--suite", "generalisation", "--episodes", str(args.episodes), "--methods", *args.methods,
                      "--workers", str(args.workers), "--no-progress"]
        doc = {**meta, **ab(args.baseline.resolve(), args.rounds, bench_args)}
        atomic_write(out / "suite_pool_ab.json", json.dumps(doc, indent=2))
        atomic_write(out / "suite_pool_ab.md", ab_markdown(doc))
        print(ab_markdown(doc))
    else:
        doc = {**meta, **rates(args.full_episodes)}
        atomic_write(out / "suite_rates.json", json.dumps(doc, indent=2))
        atomic_write(out / "suite_rates.md", rates_markdown(doc))
        print(rates_markdown(doc))
    return 0


if __name__ == "__main__":
    raise SystemExit(run(PROG, _body))
