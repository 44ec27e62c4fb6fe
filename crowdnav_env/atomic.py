"""Atomic file writes: readers (and a process killed mid-write) never see half a file.

Every file this project writes (benchmark tables, checkpoints, logs rewritten in place, videos)
goes through :func:`atomic_write` or :func:`atomic_open`: the bytes go to a temporary file in the
target's folder, are flushed and fsynced, and the temporary file is renamed over the target
(``os.replace``, atomic on POSIX and Windows). The temporary name is unique per process, thread
and call, so two writers of one path never share a temporary file: the last rename wins and both
succeed. A failed write removes its temporary file and leaves the target as it was.
"""

from __future__ import annotations

import contextlib
import os
import threading
import uuid
from pathlib import Path
from typing import IO, Callable, Iterator

__all__ = ["atomic_write", "atomic_open", "atomic_path", "temporary_name", "TMP_SUFFIX"]

#: Suffix of every temporary file; a folder can be swept of leftovers of killed writers with it.
TMP_SUFFIX = ".tmp"


def temporary_name(path: str | os.PathLike, keep_suffix: bool = False) -> Path:
    """A hidden name beside ``path``, unique per process, thread and call:
    ``.episode.<pid>-<thread>-<random>.mp4.tmp`` for ``episode.mp4``, or with ``keep_suffix``
    ``.episode.<pid>-<thread>-<random>.tmp.mp4`` (for writers that pick the format by suffix)."""
    path = Path(path)
    token = f"{os.getpid()}-{threading.get_ident()}-{uuid.uuid4().hex[:8]}"
    tail = f"{TMP_SUFFIX}{path.suffix}" if keep_suffix else f"{path.suffix}{TMP_SUFFIX}"
    return path.with_name(f".{path.stem}.{token}{tail}")


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """A temporary path (with ``path``'s suffix) for a writer that takes a file name, e.g. a video
    encoder; it replaces ``path`` when the block exits cleanly (after an fsync), and is removed on
    an exception."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_name(path, keep_suffix=True)
    try:
        yield tmp
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "w", **kwargs) -> Iterator[IO]:
    """``open``'s file object on a temporary file that replaces ``path`` when the block exits
    cleanly (after flush and fsync); on an exception the temporary file is removed and ``path``
    is untouched. ``mode`` is ``"w"`` or ``"wb"`` (plus open's keyword arguments, e.g. ``newline``).
    The parent folder is created if missing."""
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open mode must be 'w' or 'wb', got {mode!r}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_name(path)
    try:
        with open(tmp, mode, **kwargs) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def atomic_write(path: str | os.PathLike, data: str | bytes | Callable[[IO[bytes]], None]) -> None:
    """Write ``data`` (text as UTF-8, bytes, or a ``write(f)`` callable given a binary file) to
    ``path`` atomically (see the module docstring)."""
    with atomic_open(path, "wb") as f:
        if callable(data):
            data(f)
        else:
            f.write(data.encode("utf-8") if isinstance(data, str) else data)
