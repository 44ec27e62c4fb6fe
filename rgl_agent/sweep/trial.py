"""One trial of a sweep: a ``crowdnav-train`` run folder, trained (or resumed), then marked done.

A trial is finished when its folder holds ``final.safetensors`` and the done marker
(:data:`DONE_MARKER`, written atomically after training returns with the whole schedule run)
records the trial's exact configuration. Anything else is resumed: the trainer picks up the run
folder's last checkpoint. Nothing here imports ray: an attempt returns its outcome (or the
error's last line and traceback) as a plain dict, so the same function runs in a Ray task or here.
"""

from __future__ import annotations

import json
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

from crowdnav_env.atomic import atomic_write

from ..training.config import TrainConfig

__all__ = ["DONE_MARKER", "TrainFn", "error_line", "is_finished", "run_attempt", "train_run_folder"]

#: The file in a run folder that marks a trial finished (its JSON holds the trial's config).
DONE_MARKER = "sweep_done.json"

#: ``train_fn(config, folder, stop_after_s) -> finished``: trains (or resumes) the run folder;
#: False when the wall-clock budget stopped it before the end of its schedule.
TrainFn = Callable[[TrainConfig, Path, "float | None"], bool]


def _canonical(config: TrainConfig) -> Any:
    return json.loads(json.dumps(config.to_dict(), sort_keys=True))


def is_finished(folder: str | Path, config: TrainConfig) -> bool:
    """Whether ``folder`` holds the finished run of ``config`` (done marker with this exact
    configuration, and the final policy)."""
    folder = Path(folder)
    marker = folder / DONE_MARKER
    if not (marker.is_file() and (folder / "final.safetensors").is_file()):
        return False
    try:
        return json.loads(marker.read_text()).get("config") == _canonical(config)
    except (OSError, ValueError, AttributeError):
        return False


def train_run_folder(config: TrainConfig, folder: Path, stop_after_s: float | None) -> bool:
    """Train or resume the run folder through the public trainer API (what ``crowdnav-train``
    runs); True when the schedule finished."""
    from ..training.trainer import Trainer

    trainer = Trainer(config, folder, progress=False)
    trainer.learn(stop_after_s=stop_after_s)
    return not trainer.stopped_early


def error_line(exc: BaseException) -> str:
    """The last line of the exception's message, with its type: ``ValueError: bad thing``."""
    lines = [ln for ln in str(exc).strip().splitlines() if ln.strip()]
    return f"{type(exc).__name__}: {lines[-1].strip()}" if lines else type(exc).__name__


def run_attempt(train_fn: TrainFn, config: TrainConfig, folder: str, stop_after_s: float | None) -> dict[str, Any]:
    """One attempt at a trial, never raising: ``{"status": "done" | "stopped" | "failed",
    "resumed": bool, "wall_s": float, "error": str | None, "traceback": str | None}``.
    On "done" the done marker is written (atomically) last."""
    path = Path(folder)
    resumed = (path / "last.pt").is_file()
    t0 = time.perf_counter()
    try:
        finished = train_fn(config, path, stop_after_s)
        if finished:
            if not (path / "final.safetensors").is_file():
                raise RuntimeError(f"training returned but {path / 'final.safetensors'} does not exist")
            atomic_write(path / DONE_MARKER, json.dumps({"config": _canonical(config),
                                                         "finished_at": time.strftime("%Y-%m-%d %H:%M:%S")},
                                                        indent=2, sort_keys=True) + "\n")
    except Exception as e:  # noqa: BLE001 - every failure is reported to the driver, which retries it
        return {"status": "failed", "resumed": resumed, "wall_s": time.perf_counter() - t0,
                "error": error_line(e), "traceback": traceback.format_exc()}
    return {"status": "done" if finished else "stopped", "resumed": resumed, "wall_s": time.perf_counter() - t0,
            "error": None, "traceback": None}
