"""What the diagnostic scripts beside this file share: their arguments (LABEL=CHECKPOINT ...) and the Markdown
report with its command, machine, commit and time.
"""
import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, ".")
from benchmarks.common import git_rev, machine_line, write_atomic


def checkpoint_parser(default_out: str, runs_help: str = "LABEL=CHECKPOINT") -> argparse.ArgumentParser:
    """The arguments every diagnostic takes: checkpoints as LABEL=PATH, ``--episodes`` (first N seeds
    of the split), ``--split`` (test or val) and ``--out`` (the Markdown report)."""
    ap = argparse.ArgumentParser()
    ap.add_argument("runs", nargs="+", help=runs_help)
    ap.add_argument("--episodes", type=int, default=500)
    ap.add_argument("--split", default="test", choices=("test", "val"))
    ap.add_argument("--out", default=default_out)
    return ap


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


def write_report(out: str, title: str, script: str, t0: float, notes: str, columns: list[str], rows: list[str]) -> None:
    """Write a Markdown report atomically: ``title``, the command that made it (``script`` and this
    process's arguments), the machine, commit, time and seconds since ``t0``, ``notes``, and the table
    with ``columns`` and ``rows`` (each a finished ``| ... |`` line)."""
    cmd = f"python {script} " + " ".join(sys.argv[1:])
    text = (f"# {title}\n\nCommand: `{cmd}`  \nMachine: {machine_line()}; commit {git_rev()}; "
            f"{time.strftime('%Y-%m-%d %H:%M', time.gmtime())} UTC; {time.time() - t0:.0f} s.\n\n{notes}\n\n"
            "| " + " | ".join(columns) + " |\n|" + "---|" * len(columns) + "\n" + "\n".join(rows) + "\n")
    write_atomic(Path(out), text)
    print(out)
