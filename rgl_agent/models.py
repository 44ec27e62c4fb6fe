"""Transition models for planning: the robot's own kinematics plus a human motion model.

The planner receives one of these objects explicitly; it never holds or steps an env. States
use the world-frame observation layout (see :mod:`rgl_agent.features`): robot (M, 9), humans
(M, N, 5), mask (M, N). A model predicts the humans' next states from a state, independently of
the robot's candidate action (the humans never know it), and moves the robot for every
candidate action with the env's kinematics (:func:`crowdnav_env.kinematics.action_to_velocity`
semantics: holonomic action = world velocity, capped at v_pref; unicycle action = (speed,
heading change), turn first then move).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod

import numpy as np
import torch

from .nets import MotionNetwork, RobotCentricMotionNetwork

__all__ = ["RobotKinematics", "TransitionModel", "LinearModel", "LearnedModel"]


class RobotKinematics:
    """Moves robot states for a table of candidate actions. ``time_step`` in s."""

    def __init__(self, kinematics: str, time_step: float) -> None:
        if kinematics not in ("holonomic", "unicycle"):
            raise ValueError(f"kinematics must be 'holonomic' or 'unicycle', got {kinematics!r}")
        self.kinematics = kinematics
        self.time_step = float(time_step)

    def velocity(self, robot: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """robot (M, 9), actions (K, 2) -> (world velocity (M, K, 2) m/s, new theta (M, K) rad)."""
        theta = robot[:, 8:9]  # (M, 1)
        if self.kinematics == "holonomic":
            v_pref = robot[:, 7:8]  # (M, 1)
            speed = torch.sqrt(actions[:, 0] ** 2 + actions[:, 1] ** 2)[None, :]  # (1, K)
            scale = torch.where(speed > v_pref, v_pref / speed.clamp(min=1e-12), torch.ones_like(speed))
            return actions[None, :, :] * scale[..., None], theta.expand(-1, actions.shape[0])
        new_theta = torch.remainder(theta + actions[None, :, 1], 2.0 * math.pi)
        speed = actions[None, :, 0]
        return torch.stack([speed * torch.cos(new_theta), speed * torch.sin(new_theta)], dim=-1), new_theta

    def step(self, robot: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """robot (M, 9), actions (K, 2) -> (next robot states (M, K, 9), velocities (M, K, 2)).

        Next state: position + velocity * dt, the new velocity and heading; radius, goal and
        v_pref unchanged."""
        vel, theta = self.velocity(robot, actions)
        m, k = vel.shape[:2]
        pos = robot[:, None, 0:2] + vel * self.time_step
        rest = robot[:, None, 4:8].expand(m, k, 4)
        return torch.cat([pos, vel, rest, theta[..., None]], dim=-1), vel

    def step_numpy(self, robot: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`step` on float32 NumPy arrays (the single-observation search): the same
        operations in the same order, so holonomic results equal the torch ones bit for bit
        (unicycle: up to the last bit of cos / sin)."""
        theta = robot[:, 8:9]  # (M, 1)
        k = actions.shape[0]
        if self.kinematics == "holonomic":
            v_pref = robot[:, 7:8]
            speed = np.sqrt(actions[:, 0] ** 2 + actions[:, 1] ** 2)[None, :]  # (1, K)
            scale = np.where(speed > v_pref, v_pref / np.maximum(speed, np.float32(1e-12)), np.float32(1.0))
            vel = actions[None, :, :] * scale[..., None]
            new_theta = np.broadcast_to(theta, (robot.shape[0], k))
        else:
            new_theta = np.remainder(theta + actions[None, :, 1], np.float32(2.0 * math.pi))
            speed = actions[None, :, 0]
            vel = np.stack([speed * np.cos(new_theta), speed * np.sin(new_theta)], axis=-1)
        m = vel.shape[0]
        out = np.empty((m, k, robot.shape[1]), dtype=np.float32)
        np.multiply(vel, self.time_step, out=out[..., 0:2])
        out[..., 0:2] += robot[:, None, 0:2]
        out[..., 2:4] = vel
        out[..., 4:8] = robot[:, None, 4:8]
        out[..., 8] = new_theta
        return out, vel


class TransitionModel(ABC):
    """Robot kinematics plus a model of the humans' next states.

    ``network_calls`` is the number of network forward passes one :meth:`predict_humans`
    costs (0 for the linear model), used to count a decision's forward calls.
    """

    network_calls: int = 0

    def __init__(self, kinematics: str, time_step: float) -> None:
        self.robot = RobotKinematics(kinematics, time_step)
        self.time_step = float(time_step)

    @abstractmethod
    def predict_humans(self, robot: torch.Tensor, humans: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """robot (M, 9), humans (M, N, 5), mask (M, N) -> the humans' next states (M, N, 5):
        px, py (m) at t + dt, vx, vy (m/s) their velocity during the step, radius (m)."""

    def step_robot(self, robot: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """See :meth:`RobotKinematics.step`."""
        return self.robot.step(robot, actions)


class LinearModel(TransitionModel):
    """Humans keep their velocity: p' = p + v * dt, v' = v (LM-SARL-Linear, RGL-Linear)."""

    network_calls = 0

    def predict_humans(self, robot: torch.Tensor, humans: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        pos = humans[..., 0:2] + humans[..., 2:4] * self.time_step
        return torch.cat([pos, humans[..., 2:]], dim=-1)


class LearnedModel(TransitionModel):
    """MP-RGL's learned human motion: :class:`~rgl_agent.nets.MotionNetwork` or
    :class:`~rgl_agent.nets.RobotCentricMotionNetwork` (one forward call; both return world-frame
    states)."""

    network_calls = 1

    def __init__(self, network: MotionNetwork | RobotCentricMotionNetwork, kinematics: str, time_step: float) -> None:
        super().__init__(kinematics, time_step)
        self.network = network

    def predict_humans(self, robot: torch.Tensor, humans: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        return self.network(robot, humans, mask)[0]

    def explain(self, robot: torch.Tensor, humans: torch.Tensor, mask: torch.Tensor) -> dict[str, torch.Tensor]:
        """{"next_humans": (M, N, 5), "relation": the motion graph's A (M, N+1, N+1)}."""
        nxt, a = self.network(robot, humans, mask)
        return {"next_humans": nxt, "relation": a}
