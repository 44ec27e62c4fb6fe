"""``crowdnav-sweep``: a grid of methods x seeds x settings, trained and benchmarked on Ray.

Examples::

    crowdnav-sweep --out runs/sweep --methods rgl-linear mp-rgl-multistep --seeds 0 1 2 \\
        --set il_episodes=200 --set rl_episodes='[1000, 2000]' --eval-episodes 100
    crowdnav-sweep --out runs/sweep --grid grid.json --address auto --cpus-per-trial 2

``--set KEY=VALUE``: VALUE is JSON (a list is an axis of the grid), else a string; KEY is a
``crowdnav-train`` setting or ``env.<setting>``. ``--grid`` reads a JSON (or, with pyyaml, YAML)
grid; command-line options override its entries. Each trial is a ``crowdnav-train`` run folder
under ``--out``; re-running the same command skips finished trials and resumes the others.
With ``--address`` every node must see ``--out`` (a shared file system) and import this package.
Exit status: 0 when every trial finished (and was evaluated, with the eval stage), 1 when a trial
failed, was stopped by the budget or (eval stage) was not trained, 2 for a bad grid or no Ray.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from .driver import STAGES
from .grid import GridError, SweepGrid, load_grid_file

__all__ = ["build_parser", "grid_from_args", "main"]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="crowdnav-sweep", description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, type=Path, help="sweep folder: one run folder per trial, the table")
    p.add_argument("--grid", type=Path, default=None, help="grid file (.json; .yaml/.yml with pyyaml)")
    p.add_argument("--methods", nargs="+", default=None, metavar="METHOD", help="methods to train")
    p.add_argument("--seeds", nargs="+", type=int, default=None, metavar="SEED", help="training seeds")
    p.add_argument("--set", action="extend", nargs="+", default=[], metavar="KEY=VALUE",
                   help="a setting (JSON value; a list is a grid axis), repeatable")
    p.add_argument("--stage", choices=STAGES, default="both", help="train, eval (the finished trials) or both")
    p.add_argument("--address", default=None, help="join this Ray cluster (e.g. auto) instead of starting one")
    p.add_argument("--num-cpus", type=int, default=None, help="CPUs of the local Ray instance (default: every core)")
    p.add_argument("--cpus-per-trial", type=float, default=1.0,
                   help="CPUs Ray reserves per trial (2 with async_collection, which runs a collector process)")
    p.add_argument("--retries", type=int, default=0, help="retries of a failed trial (each resumes its checkpoint)")
    p.add_argument("--stop-after-minutes", type=float, default=None, help="per-trial RL wall-clock budget (resumable)")
    p.add_argument("--eval-split", choices=("test", "val"), default=None, help="benchmark split (default test)")
    p.add_argument("--eval-episodes", type=int, default=None, help="first N seeds of the split (default all)")
    p.add_argument("--eval-checkpoint", choices=("best", "final"), default=None,
                   help="which policy of each run folder is evaluated (default best)")
    p.add_argument("--dry-run", action="store_true", help="print the trials and exit")
    return p


def _parse_set(items: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise GridError(f"--set expects KEY=VALUE, got {item!r}")
        if key in out:
            raise GridError(f"--set {key} is given twice; give a list for several values: {key}='[a, b]'")
        try:
            out[key] = json.loads(text)
        except json.JSONDecodeError:
            out[key] = text
    return out


def grid_from_args(args: argparse.Namespace) -> SweepGrid:
    """The validated grid of the command line (the ``--grid`` file, overridden by options)."""
    data: dict[str, Any] = dict(load_grid_file(args.grid)) if args.grid is not None else {}
    if args.methods is not None:
        data["methods"] = args.methods
    if args.seeds is not None:
        data["seeds"] = args.seeds
    if args.set:
        settings = dict(data.get("settings") or {})
        settings.update(_parse_set(args.set))
        data["settings"] = settings
    ev = dict(data.get("eval") or {})
    for key, value in (("split", args.eval_split), ("episodes", args.eval_episodes),
                       ("checkpoint", args.eval_checkpoint)):
        if value is not None:
            ev[key] = value
    data["eval"] = ev
    return SweepGrid.from_mapping(data)


def _progress(total: int):
    finished = set()

    def on_event(name: str, line: str) -> None:
        if line.startswith(("skipped", "done", "stopped", "failed after")):
            finished.add(name)
        print(f"crowdnav-sweep [{len(finished)}/{total}] {name}: {line}", file=sys.stderr, flush=True)

    return on_event


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        grid = grid_from_args(args)
        if args.retries < 0:
            raise GridError(f"--retries must be >= 0, got {args.retries}")
        if args.cpus_per_trial <= 0:
            raise GridError(f"--cpus-per-trial must be > 0, got {args.cpus_per_trial}")
        if args.address is not None and args.num_cpus is not None:
            raise GridError("--num-cpus applies to a local Ray instance only; a cluster (--address) has its own")
    except GridError as e:
        print(f"crowdnav-sweep: error: {e}", file=sys.stderr)
        return 2
    trials = grid.trials()
    if args.dry_run:
        for t in trials:
            print(f"{t.name}\t{t.label}\t{dict(t.settings)}")
        return 0
    from .driver import run_sweep
    from .ray_backend import init_ray, require_ray

    try:
        ray = require_ray()
    except ImportError as e:
        print(f"crowdnav-sweep: error: {e}", file=sys.stderr)
        return 2
    started = init_ray(args.address, args.num_cpus)
    try:
        report = run_sweep(grid, args.out, args.stage, cpus_per_trial=args.cpus_per_trial, retries=args.retries,
                           stop_after_s=None if args.stop_after_minutes is None else 60 * args.stop_after_minutes,
                           on_event=_progress(len(trials)),
                           command="crowdnav-sweep " + " ".join(sys.argv[1:] if argv is None else argv))
    finally:
        if started:
            ray.shutdown()
    return _print_summary(report, args.out)


def _print_summary(report: dict[str, Any], out: Path) -> int:
    counts: dict[str, int] = {}
    for entry in report["trials"].values():
        status = (entry["train"] or {}).get("status", "not run")
        counts[status] = counts.get(status, 0) + 1
    print("crowdnav-sweep: " + ", ".join(f"{n} {s}" for s, n in sorted(counts.items()))
          + f" of {len(report['trials'])} trial(s); report in {out / 'sweep.json'}")
    for f in report["failed"]:
        print(f"crowdnav-sweep: FAILED {f['trial']} ({f['attempts']} attempt(s)): {f['error']}")
    if counts.get("stopped"):
        print(f"crowdnav-sweep: {counts['stopped']} trial(s) stopped by --stop-after-minutes; re-run to continue them")
    if report["table"] is not None:
        print((out / "table.md").read_text())
    return 1 if report["failed"] or counts.get("stopped") else 0


if __name__ == "__main__":
    sys.exit(main())
