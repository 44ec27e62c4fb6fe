"""Validation during training and the choice of the best checkpoint.

A validation runs the greedy policy on the first ``val_episodes`` validation seeds (after IL and
every ``val_interval`` RL episodes; with a mix of worlds, seed i plays world i % len(worlds)); the
policy with the highest average return so far is saved as ``best.safetensors``.
"""

from __future__ import annotations

import time
from typing import Any

from crowdnav_env import benchmark_seeds

from ..policies import PlanningPolicy
from .config import TrainConfig
from .records import Timing, TrainState, ValRow
from .rollout import evaluate
from .run_folder import RunFolder
from .worlds import training_envs, validation_worlds

__all__ = ["Validation"]


class Validation:
    """Validate ``policy`` and keep its best checkpoint in ``folder`` (None: nothing written).

    ``last``: the summary of the latest validation (None before the first)."""

    def __init__(self, config: TrainConfig, policy: PlanningPolicy, folder: RunFolder | None) -> None:
        self.config, self.policy, self.folder = config, policy, folder
        self.last: dict[str, Any] | None = None
        self._envs = None  # built at the first validation, then reused

    def __call__(self, state: TrainState, timing: Timing) -> dict[str, Any] | None:
        """Validate now (after ``state.rl_episodes`` RL episodes), update ``state.best_val`` /
        ``best_episode``, log the row; returns the summary (None when ``val_episodes`` is 0)."""
        cfg = self.config
        if cfg.val_episodes == 0:
            return None
        t0 = time.perf_counter()
        seeds = benchmark_seeds("val")[: cfg.val_episodes]
        if self._envs is None:
            self._envs = training_envs(cfg, min(len(seeds), 100), "discrete",
                                       validation_worlds(seeds, len(cfg.worlds)) if cfg.worlds else None)
        summary = evaluate(self.policy, seeds, cfg.env, envs=self._envs)
        better = summary["avg_return"] > state.best_val
        if better:
            state.best_val = summary["avg_return"]
            state.best_episode = state.rl_episodes
            if self.folder is not None:
                self.folder.save_best(self.policy)
        dt = time.perf_counter() - t0
        timing.val_s += dt
        if self.folder is not None:
            self.folder.val.write([ValRow.of(state.rl_episodes, summary, bool(better), dt)])
        self.last = summary
        return summary
