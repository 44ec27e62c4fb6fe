"""What every console command of the project shares: bad input ends in one line on stderr that names
it, and exit code 2, never a traceback.

:class:`ArgumentParser` prints argparse's errors as that one line (no usage block);
:func:`run` calls a command's body and turns the user's errors (a bad value, a missing file, an
unwritable output) into that line; :func:`writable_dir` / :func:`writable_file` /
:func:`existing_file` check paths before any work, so a run never fails at its end for a path it
could have refused at its start.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Callable, NoReturn, Sequence

__all__ = ["CLIError", "ArgumentParser", "run", "writable_dir", "writable_file", "existing_file", "int_at_least",
           "json_value"]


class CLIError(Exception):
    """A user error whose message is the whole story (printed as ``prog: error: message``)."""


def _user_errors() -> tuple[type[BaseException], ...]:
    """What a user's input can raise (ValueError covers ConfigError, TrainConfigError and
    PolicyFileError); anything else is a bug and keeps its traceback."""
    from .training.trainer import RunFolderError

    return (CLIError, ValueError, FileNotFoundError, NotADirectoryError, IsADirectoryError, PermissionError,
            RunFolderError)


class ArgumentParser(argparse.ArgumentParser):
    """argparse with one-line errors: ``prog: error: message`` on stderr, exit code 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def run(prog: str, body: Callable[[Sequence[str] | None], int], argv: Sequence[str] | None = None) -> int:
    """``body(argv)``; a user error becomes one stderr line and exit code 2."""
    try:
        return body(argv)
    except _user_errors() as e:
        message = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        print(f"{prog}: error: {message}", file=sys.stderr)
        return 2


def writable_dir(path: str | os.PathLike, option: str = "--out") -> Path:
    """``path`` as a folder this process can write into (created if missing), else CLIError."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise CLIError(f"{option} {path}: exists and is not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise CLIError(f"{option} {path}: cannot create the folder ({e.strerror or e})") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise CLIError(f"{option} {path}: the folder is not writable")
    return path


def writable_file(path: str | os.PathLike, option: str = "--out", suffixes: Sequence[str] | None = None) -> Path:
    """``path`` as a file this process can create or replace (its folder created if missing)."""
    path = Path(path)
    if path.is_dir():
        raise CLIError(f"{option} {path}: is a folder, expected a file name")
    if suffixes is not None and path.suffix.lower() not in suffixes:
        raise CLIError(f"{option} {path}: unsupported suffix {path.suffix!r}; valid are {list(suffixes)}")
    writable_dir(path.parent if str(path.parent) else Path("."), option=f"{option} {path}: folder")
    return path


def existing_file(path: str | os.PathLike, option: str) -> Path:
    """``path`` as an existing, readable file, else CLIError naming ``option``."""
    path = Path(path)
    if not path.is_file():
        raise CLIError(f"{option} {path}: no such file")
    if not os.access(path, os.R_OK):
        raise CLIError(f"{option} {path}: not readable")
    return path


def json_value(option: str, text: str, kind: type, what: str):
    """``text`` parsed as JSON, which must be a ``kind`` (dict, list, ...), else CLIError naming
    ``option`` and ``what`` it should be."""
    import json

    try:
        value = json.loads(text)
    except json.JSONDecodeError as e:
        raise CLIError(f"{option} {text!r} is not valid JSON: {e}") from None
    if not isinstance(value, kind):
        raise CLIError(f"{option} must be {what}, got {text!r}")
    return value


def int_at_least(low: int) -> Callable[[str], int]:
    """An argparse type: an integer >= ``low``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer >= {low}, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"expected an integer >= {low}, got {value}")
        return value

    parse.__name__ = f"integer >= {low}"
    return parse
