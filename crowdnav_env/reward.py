"""The reward function with named terms (docs/env.md, "Rewards").

One object, :class:`RewardFunction`, decides the reward of a step from two facts about it: the
smallest boundary distance ``min_dist`` between the robot and any other agent during the step
(negative: a collision), and whether the robot's end position is within its radius of its goal.
The environment calls it on the true step; the agents' planner calls the same object on
predicted states, so the numbers live in one place (:class:`~crowdnav_env.config.RewardConfig`).

Precedence on one step: collision, then success; the discomfort term applies only when neither
happened. All methods are vectorised and accept NumPy arrays or PyTorch tensors.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .config import CrowdNavConfig, RewardConfig
from .geometry import array_namespace

__all__ = ["RewardFunction", "EVENT_NONE", "EVENT_SUCCESS", "EVENT_COLLISION", "EVENT_TIMEOUT", "EVENTS"]

EVENT_NONE = "none"
EVENT_SUCCESS = "success"
EVENT_COLLISION = "collision"
EVENT_TIMEOUT = "timeout"
EVENTS = (EVENT_NONE, EVENT_SUCCESS, EVENT_COLLISION, EVENT_TIMEOUT)


@dataclass(frozen=True)
class RewardFunction:
    """Reward of one step. ``time_step`` in s scales the discomfort term."""

    config: RewardConfig
    time_step: float

    @classmethod
    def from_config(cls, config: CrowdNavConfig) -> "RewardFunction":
        return cls(config.reward, config.time_step)

    def terms(self, min_dist: Any, reached_goal: Any) -> dict[str, Any]:
        """The named terms ``success``, ``collision``, ``discomfort``; they sum to the reward.

        min_dist: smallest boundary distance in m during the step (``inf`` with nobody around).
        reached_goal: the robot ends the step within its radius of the goal. Both may be Python
        scalars (the env's step), NumPy arrays or PyTorch tensors (the planner's batches) of
        broadcastable shapes; the rule is written once, in arithmetic that all three share.
        """
        cfg = self.config
        collision = (min_dist < 0.0) * 1.0
        success = reached_goal * (1.0 - collision)
        # min(d, d_disc) - d_disc is 0 outside the discomfort zone, also for d = inf
        gap = (_minimum(min_dist, cfg.discomfort_dist) - cfg.discomfort_dist) * (
            cfg.discomfort_penalty_factor * self.time_step
        )
        # "+ 0.0" turns the -0.0 of 0 * a negative number into 0.0
        return {
            "success": success * cfg.success_reward + 0.0,
            "collision": collision * cfg.collision_penalty + 0.0,
            "discomfort": gap * (1.0 - collision) * (1.0 - success) + 0.0,
        }

    def __call__(self, min_dist: Any, reached_goal: Any) -> Any:
        """The reward: the sum of :meth:`terms`."""
        return self.total(self.terms(min_dist, reached_goal))

    @staticmethod
    def total(terms: dict[str, Any]) -> Any:
        """The reward of a dict of named terms."""
        return terms["success"] + terms["collision"] + terms["discomfort"]


def _minimum(x: Any, bound: float) -> Any:
    """Elementwise min(x, bound) for a Python number, a NumPy array or a PyTorch tensor."""
    if isinstance(x, (int, float)):
        return x if x < bound else bound
    xp = array_namespace(x)
    return np.minimum(x, bound) if xp is np else xp.clamp(x, max=bound)
