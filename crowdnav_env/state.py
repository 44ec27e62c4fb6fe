"""Typed arrays of agent states. World frame, metres, seconds, radians; float64 throughout.

The simulator keeps its state in float64 so that ORCA trajectories match the original code
(docs/env.md, "ORCA humans"); observations are cast to float32 only when they are built.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["AgentArrays", "ROBOT_STATE_DIM", "HUMAN_STATE_DIM", "ROBOT_STATE_FIELDS", "HUMAN_STATE_FIELDS"]

#: Robot full state, in this order (docs/env.md, "Observation").
ROBOT_STATE_FIELDS = ("px", "py", "vx", "vy", "radius", "gx", "gy", "v_pref", "theta")
#: Observable state of a human (or of another robot), in this order.
HUMAN_STATE_FIELDS = ("px", "py", "vx", "vy", "radius")
ROBOT_STATE_DIM = len(ROBOT_STATE_FIELDS)
HUMAN_STATE_DIM = len(HUMAN_STATE_FIELDS)


@dataclass
class AgentArrays:
    """The states of n agents of one kind (humans, or robots).

    position: (n, 2) m. velocity: (n, 2) m/s, the velocity of the last step (0 at reset).
    goal: (n, 2) m. radius: (n,) m. v_pref: (n,) m/s. theta: (n,) heading, rad.
    """

    position: np.ndarray
    velocity: np.ndarray
    goal: np.ndarray
    radius: np.ndarray
    v_pref: np.ndarray
    theta: np.ndarray

    @classmethod
    def empty(cls, n: int) -> "AgentArrays":
        return cls(
            position=np.zeros((n, 2)),
            velocity=np.zeros((n, 2)),
            goal=np.zeros((n, 2)),
            radius=np.zeros(n),
            v_pref=np.zeros(n),
            theta=np.zeros(n),
        )

    def __len__(self) -> int:
        return int(self.radius.shape[0])

    def copy(self) -> "AgentArrays":
        return AgentArrays(*(a.copy() for a in self.astuple()))

    def astuple(self) -> tuple[np.ndarray, ...]:
        return (self.position, self.velocity, self.goal, self.radius, self.v_pref, self.theta)

    def full_state(self) -> np.ndarray:
        """(n, 9) rows of px, py, vx, vy, radius, gx, gy, v_pref, theta."""
        return np.concatenate(
            [self.position, self.velocity, self.radius[:, None], self.goal, self.v_pref[:, None], self.theta[:, None]],
            axis=1,
        )

    def observable_state(self) -> np.ndarray:
        """(n, 5) rows of px, py, vx, vy, radius."""
        return np.concatenate([self.position, self.velocity, self.radius[:, None]], axis=1)
