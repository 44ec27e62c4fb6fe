"""Finished evaluation chunks on disk, so that a killed benchmark resumes where it stopped.

Every chunk (one policy spec, one env, up to ``CHUNK`` seeds) that finishes is written atomically
(:func:`crowdnav_env.atomic.atomic_write`) as ``<folder>/<row>-<digest>.json`` holding its
:func:`chunk_key` and its episode records. The key is everything that determines the records: the
row, method, variant, training seed and policy settings of the spec, what its weights are (the
sha256 of the checkpoint file's bytes; ORCA has none; a factory is named by its import path), the
full env config of the chunk (the world's settings with the spec's ``env_overrides``, defaults
filled in), the seeds, the case set and the package versions. A store opened with ``resume``
returns the records of a chunk whose file holds exactly that key; any other file (another key, a
truncated or unreadable one, records that do not match the seeds) is not trusted: the chunk runs
again and its file is replaced.

What the key cannot see: a code change that alters episodes without a version bump. Results of
another commit belong in another folder.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

from crowdnav_env.atomic import atomic_write
from crowdnav_env.config import CrowdNavConfig

from .resolve import PolicySpec

__all__ = ["ChunkStore", "chunk_key", "key_digest", "policy_identity", "file_sha256", "CHUNK_FORMAT"]

#: Bumped when the layout of a chunk file changes, so older files are not read as newer ones.
CHUNK_FORMAT = 1


def file_sha256(path: str | os.PathLike) -> str:
    """Hex sha256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def policy_identity(spec: PolicySpec) -> dict[str, Any]:
    """What a spec's policy is, as JSON data: row, method, variant, training seed, policy settings
    and ``weights`` (``"sha256:<hex>"`` of the file it loads, ``"none"`` for ORCA, or
    ``"factory:<module>.<name>"``). A missing checkpoint raises FileNotFoundError."""
    if spec.factory is not None:
        weights = f"factory:{spec.factory.__module__}.{spec.factory.__qualname__}"
    elif spec.checkpoint is not None:
        weights = "sha256:" + file_sha256(spec.checkpoint)
    elif spec.method == "orca":
        weights = "none"
    else:
        from ..pretrained import checkpoint_path

        weights = "sha256:" + file_sha256(checkpoint_path(spec.method, spec.train_seed, spec.variant))
    return {"row": spec.row, "method": spec.method, "variant": spec.variant, "train_seed": spec.train_seed,
            "policy_kwargs": dict(spec.policy_kwargs), "weights": weights}


def _unkeyable(value: Any) -> Any:
    raise ValueError(f"a chunk key holds only JSON values; got {value!r} ({type(value).__name__}): a setting given "
                     "as an object (e.g. a scenario generator) cannot be stored for resuming")


def chunk_key(spec: PolicySpec, env_kwargs: Mapping[str, Any], seeds: Sequence[int], cases: str,
              policy: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The key of one chunk (see the module docstring), as JSON-normalised data (lists, not
    tuples). ``policy``: the spec's :func:`policy_identity` when the caller has it already (it
    reads the whole checkpoint file: a plan computes it once per spec, not once per chunk)."""
    import crowdnav_env
    import rgl_agent

    config = CrowdNavConfig.from_kwargs(**{**dict(env_kwargs), **dict(spec.env_overrides)})
    policy = policy_identity(spec) if policy is None else dict(policy)
    key = {"format": CHUNK_FORMAT, "policy": policy, "env": config.to_dict(),
           "seeds": [int(s) for s in seeds], "cases": cases,
           "versions": {"crowdnav_env": crowdnav_env.__version__, "rgl_agent": rgl_agent.__version__}}
    return json.loads(json.dumps(key, sort_keys=True, default=_unkeyable))


def key_digest(key: Mapping[str, Any]) -> str:
    """Hex sha256 of a key's canonical JSON (sorted keys)."""
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode("utf-8")).hexdigest()


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9.]+", "-", text).strip("-") or "policy"


@dataclass
class ChunkStore:
    """Chunk files under ``folder``. ``resume``: :meth:`load` returns the records of a matching
    file; False: it returns None for every chunk (everything runs; finished chunks are still
    written, replacing files of the same key). ``rejected``: ``(file name, why)`` of every file
    :meth:`load` found for a key and did not trust."""

    folder: Path
    resume: bool = False
    rejected: list[tuple[str, str]] = field(default_factory=list)

    def __post_init__(self) -> None:
        if not isinstance(self.resume, bool):
            raise ValueError(f"resume must be True or False, got {self.resume!r}")
        self.folder = Path(self.folder)
        if self.folder.exists() and not self.folder.is_dir():
            raise NotADirectoryError(f"chunk folder {self.folder} exists and is not a folder")

    def path(self, key: Mapping[str, Any]) -> Path:
        """The file of ``key``: the row and training seed (for people) and the key's digest."""
        policy = key["policy"]
        seed = "" if policy["train_seed"] is None else f"-seed{policy['train_seed']}"
        return self.folder / f"{_slug(policy['row'])}{seed}-{key_digest(key)[:24]}.json"

    def files(self) -> list[Path]:
        """Every chunk file in the folder (temporary files of killed writers excluded)."""
        if not self.folder.is_dir():
            return []
        return sorted(p for p in self.folder.glob("*.json") if not p.name.startswith("."))

    def load(self, key: Mapping[str, Any]) -> list[dict[str, Any]] | None:
        """The stored records of ``key``, or None (not resuming, no file, or a file not trusted)."""
        if not self.resume:
            return None
        path = self.path(key)
        if not path.is_file():
            return None
        why = self._check(path, key)
        if isinstance(why, str):
            self.rejected.append((path.name, why))
            return None
        return why

    @staticmethod
    def _check(path: Path, key: Mapping[str, Any]) -> list[dict[str, Any]] | str:
        """The file's records, or why they are not trusted."""
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
            return f"unreadable ({type(e).__name__}: {e})"
        if not isinstance(doc, dict) or doc.get("key") != key:
            return "its key differs from this chunk's"
        records = doc.get("records")
        if not isinstance(records, list) or [r.get("seed") if isinstance(r, dict) else None
                                             for r in records] != key["seeds"]:
            return "its records do not cover the chunk's seeds"
        return records

    def save(self, key: Mapping[str, Any], records: list[dict[str, Any]]) -> Path:
        """Write ``records`` under ``key`` atomically; returns the file."""
        path = self.path(key)
        atomic_write(path, json.dumps({"key": key, "records": records}))
        return path
