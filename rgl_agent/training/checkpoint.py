"""Checkpoint I/O and the run folder's text files, written atomically (:mod:`crowdnav_env.atomic`:
a temporary file beside the target, fsynced, then renamed over it).

Checkpoints are ``torch.save`` dicts of tensors and plain values, always read back with
``torch.load(weights_only=True)`` (no arbitrary code is unpickled).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from crowdnav_env.atomic import atomic_write

__all__ = ["atomic_write_text", "load_checkpoint", "save_checkpoint"]


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    atomic_write(path, text)


def save_checkpoint(path: Path, state: dict[str, Any]) -> None:
    """``torch.save`` of ``state`` to ``path``, atomically."""
    atomic_write(path, lambda f: torch.save(state, f))


def load_checkpoint(path: Path) -> dict[str, Any]:
    """Read a training checkpoint (tensors and plain data only: ``weights_only=True``, so no
    code runs). A file holding other objects, or a corrupt or truncated one, raises ValueError
    naming it."""
    import pickle

    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        raise ValueError(f"{path}: refused: the training checkpoint holds objects other than tensors "
                         f"and plain data ({e})") from e
    except Exception as e:  # garbage bytes surface as almost any error type inside torch.load
        raise ValueError(f"{path}: corrupt or truncated training checkpoint ({e}); delete it to restart the run") from e
