"""Atomic file writes (temp file in the same folder + ``os.replace``) and checkpoint I/O.

Checkpoints are ``torch.save`` dicts of tensors and plain values, always read back with
``torch.load(weights_only=True)`` (no arbitrary code is unpickled).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import IO, Any, Callable

import torch

__all__ = ["atomic_write_text", "save_checkpoint", "load_checkpoint"]


def _tmp(path: Path) -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


def _atomic_write(path: Path, mode: str, write: Callable[[IO], None]) -> None:
    """Run ``write(f)`` on a temporary file beside ``path``, fsync it, then rename it over ``path``."""
    tmp = _tmp(path)
    try:
        with open(tmp, mode) as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def atomic_write_text(path: Path, text: str) -> None:
    _atomic_write(path, "w", lambda f: f.write(text))


def save_checkpoint(path: Path, state: dict[str, Any]) -> None:
    _atomic_write(path, "wb", lambda f: torch.save(state, f))


def load_checkpoint(path: Path) -> dict[str, Any]:
    """Read a training checkpoint (tensors and plain data only: ``weights_only=True``, so no
    code runs). A file holding other objects, or a corrupt or truncated one, raises ValueError
    naming it."""
    import pickle

    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        raise ValueError(f"{path}: refused: the training checkpoint holds objects other than tensors and plain data ({e})") from e
    except Exception as e:  # garbage bytes surface as almost any error type inside torch.load
        raise ValueError(f"{path}: corrupt or truncated training checkpoint ({e}); delete it to restart the run") from e
