"""What training does with a finished episode (IL demonstration or RL episode): whether the replay
memory receives it, what it receives, and its ``episodes.csv`` row."""

from __future__ import annotations

import time

import torch

from .config import TrainConfig
from .records import EpisodeRow
from .rollout import Episode, discounted_returns
from .seeding import PHASE_RL

__all__ = ["episode_row", "keeps", "stored_transitions"]


def keeps(config: TrainConfig, e: Episode, phase: int) -> bool:
    """Whether the replay memory receives episode ``e`` of ``phase`` (PHASE_IL or PHASE_RL):
    episodes that end in success or collision always; RL timeouts unless
    ``rl_store_timeouts=False`` (RGL's explorer); IL timeouts never."""
    return e.event in ("success", "collision") or (phase == PHASE_RL and config.rl_store_timeouts)


def stored_transitions(config: TrainConfig, e: Episode) -> dict[str, torch.Tensor]:
    """What the replay memory receives of episode ``e`` (IL and RL): all its transitions, or all
    but the last with ``store_last_transition=False`` (the RGL ablation)."""
    return e.transitions(config.env.gamma_step, drop_last=not config.store_last_transition)


def episode_row(phase: str, index: int, e: Episode, epsilon: float | None, kept: bool, gamma: float,
                memory: int, t0: float) -> EpisodeRow:
    """The log row of episode ``index`` of ``phase`` ("il" or "rl"), no losses yet; ``memory``: the
    replay memory's size now; ``t0``: ``time.perf_counter()`` when its round started."""
    g = discounted_returns(e.rewards, gamma)
    return EpisodeRow(phase=phase, episode=index, seed=e.seed, epsilon=epsilon, event=e.event, steps=e.steps,
                      return_t0=float(g[0]) if len(g) else 0.0, avg_return=float(g.mean()) if len(g) else 0.0,
                      kept=kept, value_loss=None, motion_loss=None, memory=memory, wall_s=time.perf_counter() - t0)
