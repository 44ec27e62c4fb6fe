"""Typed training state: the counters a checkpoint carries, the timing totals, the CSV log rows.

:class:`TrainState` and :class:`Timing` go into ``last.pt`` as plain dicts (``to_dict``) and come
back with ``from_dict``, which reads the dicts the trainer wrote before these classes existed
(the same keys). The row classes are one line of ``episodes.csv``, ``il.csv`` and ``val.csv``;
their field order is the files' column order.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields
from typing import Any, ClassVar

__all__ = ["STAGES", "EpisodeRow", "ILRow", "Timing", "TrainState", "ValRow", "field_names"]

#: The stages of a run, in order: nothing done; demonstrations in the memory; IL done (RL under
#: way); the schedule finished (``rl_episodes`` may still be extended on resume).
STAGES = ("start", "il_collected", "rl", "done")


def _from_dict(cls, d: dict[str, Any], what: str):
    """``cls(**d)``; keys ``d`` lacks keep their defaults (checkpoints written before a counter
    existed), unknown keys raise ValueError naming them."""
    valid = [f.name for f in fields(cls)]
    unknown = sorted(set(d) - set(valid))
    if unknown:
        raise ValueError(f"{what} has unknown key(s) {unknown}; valid are {valid}")
    return cls(**d)


@dataclass
class TrainState:
    """Where a run stands (what ``last.pt`` resumes from).

    stage: one of :data:`STAGES`. il_epoch: IL epochs done. rl_episodes: RL episodes done.
    best_val: the best validation average return so far (-inf before the first validation),
    reached after ``best_episode`` RL episodes (-1: none yet). il_kept: demonstrations kept.
    Read by name as well (``state["stage"]``), as when it was a plain dict."""

    stage: str = "start"
    il_epoch: int = 0
    rl_episodes: int = 0
    best_val: float = -math.inf
    best_episode: int = -1
    il_kept: int = 0

    def __post_init__(self) -> None:
        if self.stage not in STAGES:
            raise ValueError(f"stage must be one of {list(STAGES)}, got {self.stage!r}")

    @property
    def stage_rank(self) -> int:
        """The stage's position in :data:`STAGES` (0 = start ... 3 = done)."""
        return STAGES.index(self.stage)

    def __getitem__(self, key: str) -> Any:
        if key not in _STATE_KEYS:
            raise KeyError(f"{key!r} is not a training counter; valid are {list(_STATE_KEYS)}")
        return getattr(self, key)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["best_val"] = float(self.best_val)  # a NumPy float from the validation summary -> plain float
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainState:
        return _from_dict(cls, d, "the checkpoint's training state")


_STATE_KEYS = tuple(f.name for f in fields(TrainState))


@dataclass
class Timing:
    """Wall-clock totals (s) and counts of the run's parts, summed over resumes."""

    il_collect_s: float = 0.0
    il_train_s: float = 0.0
    rl_collect_s: float = 0.0
    rl_update_s: float = 0.0
    val_s: float = 0.0
    il_episodes: int = 0
    il_updates: int = 0
    rl_episodes: int = 0
    rl_updates: int = 0
    rl_steps: int = 0
    il_steps: int = 0
    rl_worker_collect_s: float = 0.0  # the collection worker's busy time (async collection)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Timing:
        return _from_dict(cls, d, "the checkpoint's timing")

    def report(self) -> dict[str, Any]:
        """The totals plus rates (episodes/s, ms per update or step; None where nothing ran)."""

        def rate(a, b):
            return a / b if b else None

        return {
            **self.to_dict(),
            "il_collect_episodes_per_s": rate(self.il_episodes, self.il_collect_s),
            "il_ms_per_update": rate(1000 * self.il_train_s, self.il_updates),
            "rl_episodes_per_s": rate(self.rl_episodes, self.rl_collect_s + self.rl_update_s),
            "rl_collect_episodes_per_s": rate(self.rl_episodes, self.rl_collect_s),
            "rl_worker_collect_episodes_per_s": rate(self.rl_episodes, self.rl_worker_collect_s),
            "rl_ms_per_update": rate(1000 * self.rl_update_s, self.rl_updates),
            "rl_ms_per_step_collect": rate(1000 * self.rl_collect_s, self.rl_steps),
        }


class _Row:
    """A log row: ``as_row()`` gives the CSV cells (None as an empty cell, bools as 0/1)."""

    FILE: ClassVar[str]

    def as_row(self) -> dict[str, Any]:
        out = {}
        for f in fields(self):  # type: ignore[arg-type]
            v = getattr(self, f.name)
            out[f.name] = "" if v is None else int(v) if isinstance(v, bool) else v
        return out


@dataclass
class EpisodeRow(_Row):
    """One training episode (IL demonstration or RL episode) in ``episodes.csv``.

    epsilon: the RL exploration rate (None for IL). return_t0 / avg_return: the discounted
    return from the first step / averaged over the steps. kept: whether the replay memory got
    it. value_loss / motion_loss: the mean over the updates after it (None: none ran, or IL).
    memory: transitions in the replay memory when logged. wall_s: s since its round started."""

    FILE: ClassVar[str] = "episodes.csv"
    phase: str
    episode: int
    seed: int
    epsilon: float | None
    event: str
    steps: int
    return_t0: float
    avg_return: float
    kept: bool
    value_loss: float | None
    motion_loss: float | None
    memory: int
    wall_s: float


@dataclass
class ILRow(_Row):
    """One IL epoch in ``il.csv``: mean losses over its ``updates`` minibatches of ``samples``
    stored demonstration transitions; wall_s: the epoch's duration."""

    FILE: ClassVar[str] = "il.csv"
    epoch: int
    value_loss: float
    motion_loss: float
    samples: int
    updates: int
    wall_s: float


@dataclass
class ValRow(_Row):
    """One validation in ``val.csv``, after ``rl_episode`` RL episodes: the summary metrics of
    :func:`~rgl_agent.training.rollout.summarize` (None where the summary lacks one); best:
    whether it is the best average return so far (its policy went to ``best.safetensors``)."""

    FILE: ClassVar[str] = "val.csv"
    rl_episode: int
    success: float | None
    collision: float | None
    timeout: float | None
    extra_time: float | None
    avg_return: float | None
    max_diff: float | None
    best: bool
    wall_s: float

    @classmethod
    def of(cls, rl_episode: int, summary: dict[str, Any], best: bool, wall_s: float) -> ValRow:
        metrics = {f.name: summary.get(f.name) for f in fields(cls) if f.name not in ("rl_episode", "best", "wall_s")}
        return cls(rl_episode=rl_episode, **metrics, best=best, wall_s=wall_s)


def field_names(row_class: type) -> list[str]:
    """The CSV columns of a row class, in order."""
    return [f.name for f in fields(row_class)]
