"""The run folder: its settings, its CSV logs, its resumable checkpoint and its policy files.

A folder holds one run: ``config.json`` (the settings), ``last.pt`` (the resumable checkpoint),
``episodes.csv`` / ``il.csv`` / ``val.csv`` (one row per episode / IL epoch / validation),
``timing.json``, and the policies ``best.safetensors`` and ``final.safetensors``. Opening a
folder that holds a run with other settings raises :class:`RunFolderError` unless ``overwrite``
(which empties it first); only ``rl_episodes`` may differ, so a finished run can be extended.
Every file is written atomically, so a killed run leaves whole files and, at most, hidden
temporary files, which the next opening removes.
"""

from __future__ import annotations

import csv
import json
import shutil
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

from crowdnav_env.atomic import TMP_SUFFIX, atomic_open

from .checkpoint import atomic_write_text, load_checkpoint, save_checkpoint
from .config import TrainConfig
from .records import EpisodeRow, ILRow, TrainState, ValRow, field_names

__all__ = ["EPISODE_FIELDS", "IL_FIELDS", "VAL_FIELDS", "CSVLog", "RunFolder", "RunFolderError"]

EPISODE_FIELDS = field_names(EpisodeRow)
IL_FIELDS = field_names(ILRow)
VAL_FIELDS = field_names(ValRow)


class RunFolderError(RuntimeError):
    """The output folder holds another run (different settings) and --overwrite was not given."""


def _cell(v: Any) -> Any:
    return f"{v:.6g}" if isinstance(v, float) else v


class CSVLog:
    """An append-only CSV log with a header row (created if missing)."""

    def __init__(self, path: Path, fields: Sequence[str]) -> None:
        self.path, self.fields = path, list(fields)
        if not path.exists():
            with open(path, "w", newline="") as f:
                csv.writer(f).writerow(self.fields)

    def write(self, rows: Iterable[Any]) -> None:
        """Append rows (objects with ``as_row()``: the record classes); floats to 6 significant digits."""
        with open(self.path, "a", newline="") as f:
            w = csv.DictWriter(f, self.fields)
            for row in rows:
                cells = row.as_row()
                w.writerow({k: _cell(cells.get(k, "")) for k in self.fields})

    def keep(self, pred: Callable[[dict[str, str]], bool]) -> None:
        """Rewrite the log with the rows ``pred`` accepts: on resume, drop the rows written after
        the checkpoint, and any row a kill cut short (missing fields, or fields ``pred`` cannot
        parse)."""

        def ok(r: dict[str, str]) -> bool:
            if None in r or None in r.values():
                return False
            try:
                return bool(pred(r))
            except (TypeError, ValueError):
                return False

        with open(self.path, newline="") as f:
            rows = [r for r in csv.DictReader(f) if ok(r)]
        with atomic_open(self.path, "w", newline="") as f:
            f.write(",".join(self.fields) + "\n")
            csv.DictWriter(f, self.fields).writerows(rows)


class RunFolder:
    """The files of one run in ``path`` (created if missing); see the module docstring."""

    def __init__(self, path: str | Path, config: TrainConfig, overwrite: bool = False) -> None:
        self.path = Path(path)
        self._check(config, overwrite)
        self.path.mkdir(parents=True, exist_ok=True)
        for stale in self.path.glob(f".*{TMP_SUFFIX}"):  # left by a process killed mid-write
            stale.unlink()
        config.save(self.path / "config.json")
        self.episodes = CSVLog(self.path / EpisodeRow.FILE, EPISODE_FIELDS)
        self.il = CSVLog(self.path / ILRow.FILE, IL_FIELDS)
        self.val = CSVLog(self.path / ValRow.FILE, VAL_FIELDS)

    def _check(self, config: TrainConfig, overwrite: bool) -> None:
        out, cfg_path = self.path, self.path / "config.json"
        if out.exists() and not out.is_dir():
            raise RunFolderError(f"{out} exists and is not a folder; choose another run folder")
        if not (out.exists() and any(out.iterdir())):
            return
        if overwrite:
            shutil.rmtree(out)
        elif cfg_path.exists():
            old = TrainConfig.load(cfg_path)
            if old.replace(rl_episodes=config.rl_episodes) != config:
                new = config.to_dict()
                diff = {k: (v, new[k]) for k, v in old.to_dict().items() if new[k] != v}
                raise RunFolderError(
                    f"{out} holds a run with other settings {diff} (old, new); pass overwrite=True "
                    "(--overwrite) to replace it or choose another folder")
        else:
            raise RunFolderError(f"{out} exists and is not a run folder; "
                                 "pass overwrite=True (--overwrite) or choose another")

    @property
    def checkpoint_path(self) -> Path:
        return self.path / "last.pt"

    def load_checkpoint(self) -> dict[str, Any] | None:
        """The checkpoint to resume from (None: the run starts afresh)."""
        return load_checkpoint(self.checkpoint_path) if self.checkpoint_path.exists() else None

    def truncate_logs(self, state: TrainState | None) -> None:
        """Keep the log rows the checkpoint's ``state`` covers (None: no checkpoint, keep none)."""
        if state is None:
            for log in (self.episodes, self.il, self.val):
                log.keep(lambda r: False)
            return
        rank = state.stage_rank
        self.episodes.keep(lambda r: (r["phase"] == "il" and rank >= 1)
                           or (r["phase"] == "rl" and int(r["episode"]) < state.rl_episodes))
        self.il.keep(lambda r: int(r["epoch"]) < state.il_epoch)
        self.val.keep(lambda r: rank >= 2 and int(r["rl_episode"]) <= state.rl_episodes)

    def save_checkpoint(self, payload: dict[str, Any], timing_report: dict[str, Any]) -> None:
        """Write ``last.pt`` (tensors and plain data), then ``timing.json``."""
        save_checkpoint(self.checkpoint_path, payload)
        atomic_write_text(self.path / "timing.json", json.dumps(timing_report, indent=2) + "\n")

    def save_best(self, policy) -> None:
        policy.save(self.path / "best.safetensors")

    def save_final(self, policy) -> None:
        """``final.safetensors``; also ``best.safetensors`` if no validation wrote one."""
        policy.save(self.path / "final.safetensors")
        if not (self.path / "best.safetensors").exists():
            self.save_best(policy)
