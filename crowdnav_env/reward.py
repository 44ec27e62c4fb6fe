"""The reward function with named terms (REFERENCE sections 1 and 3).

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

        min_dist: (...) smallest boundary distance in m during the step (``inf`` with nobody
        around). reached_goal: (...) bool, the robot ends the step within its radius of the goal.
        """
        cfg = self.config
        collision = min_dist < 0.0
        success = reached_goal & ~collision
        discomfort = (min_dist < cfg.discomfort_dist) & ~collision & ~success
        gap = (min_dist - cfg.discomfort_dist) * (cfg.discomfort_penalty_factor * self.time_step)
        return {
            # "+ 0.0" turns the -0.0 of False * negative penalty into 0.0
            "success": success * cfg.success_reward + 0.0,
            "collision": collision * cfg.collision_penalty + 0.0,
            # where() keeps an infinite min_dist from turning 0 * inf into NaN
            "discomfort": _where(discomfort, gap, 0.0),
        }

    def __call__(self, min_dist: Any, reached_goal: Any) -> Any:
        """The reward, shape of the broadcast inputs."""
        t = self.terms(min_dist, reached_goal)
        return t["success"] + t["collision"] + t["discomfort"]

    def scalar(self, min_dist: float, reached_goal: bool) -> tuple[float, dict[str, float]]:
        """One robot's step: (reward, terms as Python floats)."""
        terms = self.terms(np.float64(min_dist), np.bool_(reached_goal))
        terms = {k: float(v) for k, v in terms.items()}
        return terms["success"] + terms["collision"] + terms["discomfort"], terms


def _where(cond: Any, a: Any, b: float) -> Any:
    xp = array_namespace(cond)
    if xp is np:
        return np.where(cond, a, b)
    return xp.where(cond, a, xp.full_like(a, b))
