"""What the diagnostic scripts beside this file share: their arguments (LABEL=CHECKPOINT ...), the greedy
test episodes they read, and the Markdown report with its command, machine, commit and time.

Not a script: the scripts beside it import it by putting their own folder on ``sys.path``. Their
reports go beside them (this folder) unless ``--out`` says otherwise.
"""
import argparse
import sys
import time
from pathlib import Path

import torch

from crowdnav_env import CrowdNavConfig
from crowdnav_env.atomic import atomic_write
from rgl_agent.evaluation.provenance import git_rev, machine_line
from rgl_agent.rollout import Episode, make_envs, planner_chooser, run_episodes
from rgl_agent.training.rollout import summarize

#: This folder: where the reports go by default.
HERE = Path(__file__).resolve().parent


def checkpoint_parser(script: str, runs_help: str = "LABEL=CHECKPOINT") -> argparse.ArgumentParser:
    """The arguments every diagnostic takes: checkpoints as LABEL=PATH, ``--episodes`` (first N seeds
    of the split), ``--split`` (test or val) and ``--out`` (the Markdown report; default: ``script``'s
    name with ``.md``, in this folder)."""
    ap = argparse.ArgumentParser(prog=f"python {relative(script)}")
    ap.add_argument("runs", nargs="+", help=runs_help)
    ap.add_argument("--episodes", type=int, default=500)
    ap.add_argument("--split", default="test", choices=("test", "val"))
    ap.add_argument("--out", type=Path, default=HERE / f"{Path(script).stem}.md",
                    help="the report (default: %(default)s)")
    return ap


def relative(script: str) -> str:
    """``script``'s path from the repository root (``benchmarks/experiments/ablations/NAME.py``)."""
    return Path(script).resolve().relative_to(HERE.parents[2]).as_posix()


def parse_checkpoints(ap: argparse.ArgumentParser, specs: list[str]) -> list[tuple[str, str]]:
    """``["LABEL=PATH", ...]`` -> [(label, path)]; an argparse error names a malformed spec or a
    missing file."""
    out = []
    for spec in specs:
        if "=" not in spec:
            ap.error(f"expected LABEL=CHECKPOINT, got {spec!r}")
        label, path = spec.split("=", 1)
        if not Path(path).is_file():
            ap.error(f"checkpoint {path!r} of {label!r} does not exist")
        out.append((label, path))
    return out


def greedy_episodes(policy, seeds: list[int], config: CrowdNavConfig,
                    num_envs: int = 100) -> tuple[dict[str, float], list[Episode]]:
    """The summary and the episodes (every observation kept) of ``policy``'s greedy planner actions on
    ``seeds`` with ``config`` (discrete actions), ``num_envs`` at a time."""
    envs = make_envs(config, max(1, min(num_envs, len(seeds))), action_type="discrete")
    with torch.no_grad():
        episodes = run_episodes(envs, seeds, planner_chooser(policy), keep_obs=True)
    return summarize(episodes, config), episodes


def write_report(out: str | Path, title: str, script: str, t0: float, notes: str, columns: list[str],
                 rows: list[str]) -> None:
    """Write a Markdown report atomically: ``title``, the command that made it (``script``, the
    caller's ``__file__``, and this process's arguments), the machine, commit, time and seconds since
    ``t0``, ``notes``, and the table with ``columns`` and ``rows`` (each a finished ``| ... |`` line)."""
    cmd = f"python {relative(script)} " + " ".join(sys.argv[1:])
    rev = git_rev(HERE)  # the commit of this checkout, wherever the script was started from
    text = (f"# {title}\n\nCommand: `{cmd}`  \nMachine: {machine_line()}; commit {rev}; "
            f"{time.strftime('%Y-%m-%d')}; {time.time() - t0:.0f} s.\n\n{notes}\n\n"
            "| " + " | ".join(columns) + " |\n|" + "---|" * len(columns) + "\n" + "\n".join(rows) + "\n")
    atomic_write(Path(out), text)
    print(out)
