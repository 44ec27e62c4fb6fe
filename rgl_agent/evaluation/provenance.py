"""What a result was measured on: the machine, the Python, the commit. Every result file written by
the benchmark and the speed scripts carries these."""

from __future__ import annotations

import os
import platform
import subprocess
from pathlib import Path

__all__ = ["cpu_model", "machine", "machine_line", "git_rev"]


def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo ("unknown" elsewhere)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown"


def machine() -> dict[str, str | int]:
    """CPU model, core count, Python version and platform."""
    return {"cpu": cpu_model(), "nproc": os.cpu_count() or 0, "python": platform.python_version(),
            "platform": platform.platform()}


def machine_line() -> str:
    return f"{cpu_model()}, {os.cpu_count()} cores"


def git_rev(path: str | os.PathLike | None = None) -> str:
    """Short hash of HEAD of the checkout holding ``path`` (default: the current folder), with
    "+dirty" when it has uncommitted changes; "unknown" outside a git checkout."""
    folder = None if path is None else (Path(path) if Path(path).is_dir() else Path(path).parent)
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                             check=True, cwd=folder).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                               text=True, check=True, cwd=folder).stdout
        return rev + ("+dirty" if dirty.strip() else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
