"""How long the generalisation suite takes: one worker pool per world against one pool for the
whole suite, and the per-world cost of each shipped method, to size the full 500-episode suite.

``ab``: runs ``crowdnav-bench --suite generalisation`` (default ``--episodes 20 --methods orca
rgl-linear mp-rgl-rc``) alternately from a baseline checkout (a commit before the one pool; one
pool per world) and from this checkout, ``--rounds`` times each (A B A B ...: the machine's
other load hits both alike), recording the command's own wall time, the CPU time of its whole
process tree (sampled every 0.2 s, so a worker's last fraction of a second before it exits can be
missed) and, with ``--load-log``, the mean load while it ran; it checks that both write the same
``suite.json`` rows, and writes the result after every run. ``collect`` makes the same result
from finished run folders (A B A B ...), e.g. those of an ``ab`` that was stopped.

``rates``: one chunk (25 episodes, the suite's unit of work) of each method's lowest shipped
training seed in every world, in this process (one torch thread, one core): episodes per CPU
second per (method, world), and from them the core-hours of the full suite (every shipped
policy x 10 worlds x ``--full-episodes`` episodes). It writes after every cell and a rerun
measures only the cells still missing.

    python benchmarks/experiments/suite_pool/suite_pool_speed.py ab --baseline /tmp/base --rounds 2
    python benchmarks/experiments/suite_pool/suite_pool_speed.py collect /tmp/w/per_world_pools-0 /tmp/w/one_pool-0
    python benchmarks/experiments/suite_pool/suite_pool_speed.py rates --methods mp-rgl-rc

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
from typing import Any, Callable, Sequence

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


def load_during(load_log: Path | None, start: float, end: float) -> float | None:
    """Mean 1-minute load average over [start, end] (epoch s) from a log of ``<epoch s>
    <contents of /proc/loadavg>`` lines; None without a log or samples in the window."""
    if load_log is None or not load_log.is_file():
        return None
    samples = []
    for line in load_log.read_text().splitlines():
        parts = line.split()
        if len(parts) >= 2 and start <= float(parts[0]) <= end:
            samples.append(float(parts[1]))
    return sum(samples) / len(samples) if samples else None


def run_record(name: str, out: Path, load_log: Path | None, wall_s: float | None = None,
               cpu_s: float | None = None) -> dict[str, Any]:
    """What one finished run measured: the command's own wall time (``meta.wall_s`` of its
    suite.json: the evaluation, not the interpreter's start), the process's wall and tree CPU
    where this script ran it, the mean load while it ran, and its rows."""
    doc = json.loads((out / "suite.json").read_text())
    end = (out / "suite.json").stat().st_mtime
    return {"name": name, "folder": str(out), "bench_wall_s": doc["meta"]["wall_s"], "process_wall_s": wall_s,
            "cpu_s": cpu_s, "load_1min_mean": load_during(load_log, end - doc["meta"]["wall_s"], end),
            "rows_json": json.dumps(doc["rows"], sort_keys=True)}


def bench_once(root: Path, argv: list[str], out: Path, name: str, load_log: Path | None) -> dict[str, Any]:
    """One run of the command from checkout ``root`` into ``out``."""
    env = {**os.environ, "PYTHONPATH": str(root)}
    proc = subprocess.Popen([sys.executable, "-c", ENTRY, *argv, "--out", str(out)], cwd=root, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall, cpu = tree_cpu_s(proc)
    err = proc.stderr.read() if proc.stderr else ""
    if proc.returncode != 0:
        raise RuntimeError(f"{root}: crowdnav-bench failed ({proc.returncode}): {err.strip()[-500:]}")
    return run_record(name, out, load_log, wall, cpu)


def summarise_runs(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Rounds (A then B, in run order), their wall-time ratios and whether all rows agree."""
    a = [r for r in records if r["name"] == "per_world_pools"]
    b = [r for r in records if r["name"] == "one_pool"]
    ratio = [x["bench_wall_s"] / y["bench_wall_s"] for x, y in zip(a, b)]
    rows = {r["rows_json"] for r in records}
    return {"runs": [{k: v for k, v in r.items() if k != "rows_json"} for r in records],
            "wall_ratio_per_round": ratio, "identical_rows": len(rows) == 1}


def ab(baseline: Path, rounds: int, bench_args: list[str], work: Path, load_log: Path | None,
       write: Callable[[dict[str, Any]], None]) -> dict[str, Any]:
    """A B A B ...; the result is written after every run (a killed comparison keeps its rounds)."""
    roots = {"per_world_pools": baseline, "one_pool": ROOT}
    records: list[dict[str, Any]] = []
    doc: dict[str, Any] = {}
    for r in range(rounds):
        for name in ("per_world_pools", "one_pool"):
            print(f"{PROG}: round {r + 1}/{rounds}: {name}", file=sys.stderr, flush=True)
            records.append(bench_once(roots[name], bench_args, work / f"{name}-{r}", name, load_log))
            doc = summarise_runs(records)
            write(doc)
    return doc


def ab_markdown(doc: dict[str, Any]) -> str:
    def num(x, fmt):
        return "-" if x is None else format(x, fmt)

    lines = ["# The suite: one pool per world (A) against one pool for the suite (B)", "",
             f"Command: `{doc['command']}`  ", f"Machine: {doc['machine']}; commit {doc['git']} (B), baseline "
             f"{doc['baseline_git']} (A); `crowdnav-bench {' '.join(doc['bench_args'])}`.", "",
             "Wall: the command's own `meta.wall_s` (its evaluation, after start-up and building the specs). "
             "CPU: the command's process tree, where this script ran it. Load: the mean 1-minute load average "
             "while it ran (the machine has 2 cores).", "",
             "| run | variant | wall (s) | CPU (s) | load avg |", "|---|---|---|---|---|"]
    for k, r in enumerate(doc["runs"]):
        lines.append(f"| {k + 1} | {'A: one pool per world' if r['name'] == 'per_world_pools' else 'B: one pool'} | "
                     f"{r['bench_wall_s']:.0f} | {num(r['cpu_s'], '.0f')} | {num(r['load_1min_mean'], '.1f')} |")
    ratios = ", ".join(f"{x:.2f}" for x in doc["wall_ratio_per_round"]) or "-"
    lines += ["", f"Wall time A / B per round: {ratios}. suite.json rows identical in every run: "
              f"{doc['identical_rows']}.", ""]
    return "\n".join(lines)


def rates(methods: Sequence[str], full_episodes: int, cells: dict[str, dict[str, dict[str, float]]],
          write: Callable[[dict[str, Any]], None]) -> dict[str, Any]:
    """One chunk per (method, world) in this process, skipping the cells already in ``cells`` (a
    rerun completes an interrupted one); the result is written after every cell."""
    import torch

    torch.set_num_threads(1)
    seeds = benchmark_seeds("test")[:CHUNK]
    doc: dict[str, Any] = {}
    for method in methods:
        spec = (PolicySpec("orca", env_overrides=ORCA_ENV) if method == "orca"
                else PolicySpec(method, train_seed=pretrained_seeds(method)[0]))
        for world in GENERALISATION:
            if world.name in cells.get(method, {}):
                continue
            wall0, cpu0 = time.perf_counter(), time.process_time()
            evaluate_specs([spec], world.env_kwargs(), seeds, workers=1)
            wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
            cells.setdefault(method, {})[world.name] = {"wall_s": wall, "cpu_s": cpu,
                                                        "episodes_per_cpu_s": len(seeds) / cpu}
            print(f"{PROG}: {method} in {world.name}: {len(seeds) / cpu:.2f} episodes per CPU s", file=sys.stderr,
                  flush=True)
            doc = rates_summary(cells, len(seeds), full_episodes)
            write(doc)
    return doc or rates_summary(cells, len(seeds), full_episodes)


def rates_summary(cells: dict[str, dict[str, dict[str, float]]], episodes: int, full_episodes: int) -> dict[str, Any]:
    """The cells and, for every method measured in all ten worlds, the core-hours of its shipped
    policies (ORCA: the suite's two margins) over ``full_episodes`` episodes per world."""
    names = {w.name for w in GENERALISATION}
    complete = [m for m, by_world in cells.items() if set(by_world) >= names]
    policies = {m: (2 if m == "orca" else len(pretrained_seeds(m))) for m in cells}
    core_s = {m: policies[m] * full_episodes * sum(1 / c["episodes_per_cpu_s"] for c in cells[m].values())
              for m in complete}
    missing = [m for m in shipped_methods() if m not in complete]
    return {"episodes_per_cell": episodes, "cells": cells, "policies": policies, "full_episodes": full_episodes,
            "core_hours": {m: s / 3600 for m, s in core_s.items()}, "core_hours_measured": sum(core_s.values()) / 3600,
            "methods_not_measured": missing}


def rates_markdown(doc: dict[str, Any]) -> str:
    names = [w.name for w in GENERALISATION]
    lines = ["# Episodes per CPU second of each shipped method in each suite world", "",
             f"Command: `{doc['command']}`  ", f"Machine: {doc['machine']}; commit {doc['git']}; one process, one "
             f"torch thread, {doc['episodes_per_cell']} episodes (one lock-step chunk) per cell, the lowest shipped "
             "training seed; CPU time (`time.process_time`), so the machine's other load slows the wall clock "
             "more than these numbers.", "",
             "| method | " + " | ".join(names) + " | shipped policies | core-hours, full suite |",
             "|---|" + "---|" * (len(names) + 2)]
    for method, by_world in doc["cells"].items():
        cells = [f"{by_world[n]['episodes_per_cpu_s']:.2f}" if n in by_world else "-" for n in names]
        hours = doc["core_hours"].get(method)
        lines.append(f"| {method} | " + " | ".join(cells) + f" | {doc['policies'][method]} | "
                     + ("-" if hours is None else f"{hours:.1f}") + " |")
    lines += ["", f"Measured methods, every shipped policy x 10 worlds x {doc['full_episodes']} episodes: "
              f"{doc['core_hours_measured']:.1f} core-hours of CPU time."]
    if doc["methods_not_measured"]:
        lines.append(f"Not measured in every world: {', '.join(doc['methods_not_measured'])}.")
    return "\n".join(lines + [""])


def _body(argv: Sequence[str] | None) -> int:
    ap = ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=HERE, help="output folder (default: this script's)")
    sub = ap.add_subparsers(dest="mode", required=True)
    p_ab = sub.add_parser("ab", help="per-world pools (baseline checkout) against one pool (this checkout)")
    p_ab.add_argument("--baseline", type=Path, required=True, help="a checkout of a commit before the one pool")
    p_ab.add_argument("--rounds", type=int_at_least(1), default=2)
    p_ab.add_argument("--episodes", type=int_at_least(1), default=20)
    p_ab.add_argument("--methods", nargs="+", default=["orca", "rgl-linear", "mp-rgl-rc"])
    p_ab.add_argument("--workers", type=int_at_least(1), default=os.cpu_count() or 1)
    p_ab.add_argument("--baseline-commit", default=None, help="the baseline's commit (for a checkout without .git)")
    p_ab.add_argument("--work", type=Path, default=None, help="where the runs write (default: a new temporary folder)")
    p_ab.add_argument("--load-log", type=Path, default=None,
                      help="lines '<epoch s> <contents of /proc/loadavg>' sampled while the runs go")
    p_collect = sub.add_parser("collect", help="the A/B result from finished run folders (A B A B ... order)")
    p_collect.add_argument("runs", type=Path, nargs="+", metavar="RUN_FOLDER")
    p_collect.add_argument("--load-log", type=Path, default=None)
    p_collect.add_argument("--baseline-commit", default=None,
                           help="the baseline's commit (for a checkout without .git)")
    p_rates = sub.add_parser("rates", help="episodes per CPU second per method and world; full-suite core-hours")
    p_rates.add_argument("--methods", nargs="+", default=None, help="default: every shipped method")
    p_rates.add_argument("--full-episodes", type=int_at_least(1), default=500)
    args = ap.parse_args(argv)
    out = writable_dir(args.out)
    meta = {"command": f"{PROG} " + " ".join(sys.argv[1:] if argv is None else argv), "machine": machine_line(),
            "git": git_rev(ROOT)}

    def write_ab(doc: dict[str, Any]) -> None:
        atomic_write(out / "suite_pool_ab.json", json.dumps({**meta, **doc}, indent=2))
        atomic_write(out / "suite_pool_ab.md", ab_markdown({**meta, **doc}))

    if args.mode == "ab":
        if not (args.baseline / "rgl_agent" / "evaluation" / "cli.py").is_file():
            raise CLIError(f"--baseline {args.baseline}: not a checkout of this project (no rgl_agent/evaluation)")
        bench_args = ["--suite", "generalisation", "--episodes", str(args.episodes), "--methods", *args.methods,
                      "--workers", str(args.workers), "--no-progress"]
        meta.update(bench_args=bench_args, baseline=str(args.baseline.resolve()),
                    baseline_git=args.baseline_commit or git_rev(args.baseline))
        work = writable_dir(args.work, "--work") if args.work else Path(tempfile.mkdtemp(prefix="suite-pool-"))
        ab(args.baseline.resolve(), args.rounds, bench_args, work, args.load_log, write_ab)
    elif args.mode == "collect":
        if len(args.runs) % 2:
            raise CLIError(f"collect needs run folders in A B pairs, got {len(args.runs)}")
        records = [run_record("per_world_pools" if k % 2 == 0 else "one_pool", folder, args.load_log)
                   for k, folder in enumerate(args.runs)]
        first = json.loads((args.runs[0] / "suite.json").read_text())["meta"]
        meta.update(bench_args=first["command"].split()[1:], baseline=str(args.runs[0]),
                    baseline_git=args.baseline_commit or first["git"],
                    git=json.loads((args.runs[1] / "suite.json").read_text())["meta"]["git"])
        write_ab(summarise_runs(records))
    else:
        previous = out / "suite_rates.json"
        cells = json.loads(previous.read_text())["cells"] if previous.is_file() else {}

        def write_rates(doc: dict[str, Any]) -> None:
            atomic_write(previous, json.dumps({**meta, **doc}, indent=2))
            atomic_write(out / "suite_rates.md", rates_markdown({**meta, **doc}))

        write_rates(rates(args.methods or shipped_methods(), args.full_episodes, cells, write_rates))
    print((out / ("suite_rates.md" if args.mode == "rates" else "suite_pool_ab.md")).read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(run(PROG, _body))
