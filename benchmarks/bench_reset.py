"""Reset speed: time per ``CrowdNavEnv.reset(seed=s)`` of circle crossing at N humans.

Each configuration resets one env ``--resets`` times (seeds 1 .. resets, after a warm-up reset with
seed 0), ``--repeats`` times interleaved over the N values, and keeps the best repeat: on a shared
machine the best is the least disturbed. The clock is this thread's CPU time by default (waiting for
a core is not counted; ``--clock wall`` for ``perf_counter``). The same seeds are reset in every
run, so two checkouts compare on identical work: run the script with ``PYTHONPATH`` naming the other
checkout (the code measured is the ``crowdnav_env`` that Python imports; the results record its
commit). For counts that the machine's load does not move, run one configuration under callgrind,
``valgrind --tool=callgrind python benchmarks/bench_reset.py --humans 20 --resets 200 --repeats 1
--out /tmp/r``, against ``--resets 20``: the difference over 180 is the instructions per reset.

    python benchmarks/bench_reset.py [--humans 5 10 20] [--resets 200] [--repeats 5] [--clock cpu]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import crowdnav_env
from crowdnav_env.atomic import atomic_write
from crowdnav_env.gym_env import CrowdNavEnv
from rgl_agent.evaluation.provenance import git_rev, machine

RESULTS = Path(__file__).resolve().parent / "results"
#: --clock: "cpu" (this thread's CPU time) or "wall" (perf_counter)
CLOCKS = {"cpu": time.thread_time, "wall": time.perf_counter}


def reset_run(env: CrowdNavEnv, resets: int, clock) -> float:
    """Seconds per ``env.reset(seed=s)`` over seeds 1 .. resets."""
    t0 = clock()
    for seed in range(1, resets + 1):
        env.reset(seed=seed)
    return (clock() - t0) / resets


def measure(humans: list[int], resets: int, repeats: int, clock) -> list[dict[str, Any]]:
    """Best of ``repeats`` interleaved runs per human count: us per reset."""
    envs = {n: CrowdNavEnv(human_num=n) for n in humans}
    for env in envs.values():
        env.reset(seed=0)
    best = {n: float("inf") for n in humans}
    for _ in range(repeats):
        for n, env in envs.items():
            best[n] = min(best[n], reset_run(env, resets, clock))
    return [{"humans": n, "reset_us": best[n] * 1e6, "resets_per_s": 1.0 / best[n]} for n in humans]


def write(rows: list[dict[str, Any]], meta: dict[str, Any], out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    atomic_write(out / "reset_speed.json", json.dumps({"meta": meta, "rows": rows}, indent=2) + "\n")
    m = meta["machine"]
    lines = [
        "# Reset speed: `CrowdNavEnv.reset(seed=s)`, circle crossing",
        "",
        f"Command: `{meta['command']}`  ",
        (f"Machine: {m['cpu']}, {m['nproc']} cores (shared; load average {meta['load_average']} at the start, "
         f"{meta['load_average_end']} at the end), Python {m['python']}  "),
        (f"Commit of the crowdnav_env measured: {meta['git']}, {meta['date']}; best of {meta['repeats']} interleaved "
         f"runs of {meta['resets']} resets (seeds 1 to {meta['resets']}); clock: {meta['clock']}."),
        "",
        "| humans | us per reset | resets/s |",
        "|---|---|---|",
    ]
    lines += [f"| {r['humans']} | {r['reset_us']:.0f} | {r['resets_per_s']:,.0f} |" for r in rows]
    atomic_write(out / "reset_speed.md", "\n".join(lines) + "\n")
    print("\n".join(lines))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--humans", type=int, nargs="+", default=[5, 10, 20])
    ap.add_argument("--resets", type=int, default=200, help="resets per run")
    ap.add_argument("--repeats", type=int, default=5, help="interleaved runs per human count (best kept)")
    ap.add_argument("--out", type=Path, default=RESULTS, help="output folder (default: benchmarks/results)")
    ap.add_argument("--clock", choices=sorted(CLOCKS), default="cpu",
                    help="cpu: this thread's CPU time (default; robust on a shared machine); wall: perf_counter")
    args = ap.parse_args(argv)
    if args.resets < 1 or args.repeats < 1 or min(args.humans) < 0:
        raise ValueError(f"--resets and --repeats must be >= 1 and --humans >= 0, got {args.resets}, "
                         f"{args.repeats} and {args.humans}")
    meta = {
        "command": ("python benchmarks/bench_reset.py " + " ".join(argv if argv is not None else sys.argv[1:])).strip(),
        "machine": machine(), "resets": args.resets, "repeats": args.repeats, "clock": args.clock,
        "load_average": " ".join(f"{x:.1f}" for x in os.getloadavg()),
        "date": time.strftime("%Y-%m-%d"), "git": git_rev(Path(crowdnav_env.__file__).resolve().parent),
    }
    rows = measure(args.humans, args.resets, args.repeats, CLOCKS[args.clock])
    meta["load_average_end"] = " ".join(f"{x:.1f}" for x in os.getloadavg())
    write(rows, meta, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
