"""The observation builder shared by the Gymnasium and PettingZoo adapters.

An observation of robot i is a dict of fixed-shape float32 arrays (world frame):

- ``robot`` (9,): i's full state px, py (m), vx, vy (m/s), radius (m), gx, gy (m), v_pref (m/s),
  theta (rad).
- ``humans`` (slots, 5): observable states px, py, vx, vy, radius of the humans, then of the other
  robots (multi-robot env), then zero padding. Velocities are those of the last step.
- ``mask`` (slots,): 1.0 for a real agent, 0.0 for padding or a robot that has left.

``slots`` is at least 1, so an empty crowd keeps fixed, non-empty shapes (all masked out).
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

import math

from .config import CrowdNavConfig
from .state import HUMAN_STATE_DIM, ROBOT_STATE_DIM, AgentArrays

__all__ = ["observation_space", "observation_slots", "observe", "state_bounds"]


def observation_slots(human_num: int, robot_num: int) -> int:
    """Rows of the ``humans`` array: every human and every other robot, at least 1."""
    return max(1, human_num + robot_num - 1)


def state_bounds(config: CrowdNavConfig) -> tuple[float, float, float]:
    """Physical bounds (position m, speed m/s, radius m) that no state of an episode can exceed.

    Positions stay within the spawn region's extent plus the farthest any agent can travel in
    ``time_limit`` at its top speed (ORCA and the kinematics cap every speed at v_pref).
    """
    # humans may exceed v_pref by float32 rounding (crowdnav_env.humans.SPEED_TOLERANCE)
    v_max = max(config.robot_v_pref, config.human_v_pref, 1.5 if config.randomize_attributes else 0.0) * (1.0 + 1e-5)
    r_max = max(config.robot_radius, config.human_radius, 0.5 if config.randomize_attributes else 0.0)
    if config.scenario == "circle_crossing":
        extent = config.circle_radius + v_max
    else:
        extent = max(config.square_width, config.circle_radius)
    return extent + v_max * config.time_limit + 1.0, v_max, r_max


def observation_space(config: CrowdNavConfig, slots: int) -> spaces.Dict:
    """The Dict space of :func:`observe` with finite bounds from :func:`state_bounds`."""
    p, v, r = state_bounds(config)
    robot_low = np.float32([-p, -p, -v, -v, 0.0, -p, -p, 0.0, -math.pi])
    robot_high = np.float32([p, p, v, v, r, p, p, v, 2.0 * math.pi])
    human_low = np.broadcast_to(np.float32([-p, -p, -v, -v, 0.0]), (slots, HUMAN_STATE_DIM))
    human_high = np.broadcast_to(np.float32([p, p, v, v, r]), (slots, HUMAN_STATE_DIM))
    return spaces.Dict(
        {
            "robot": spaces.Box(robot_low, robot_high, dtype=np.float32),
            "humans": spaces.Box(human_low.copy(), human_high.copy(), dtype=np.float32),
            "mask": spaces.Box(0.0, 1.0, (slots,), np.float32),
        }
    )


def observe(robots: AgentArrays, humans: AgentArrays, robot_active: np.ndarray, index: int, slots: int) -> dict[str, np.ndarray]:
    """Observation of robot ``index``: itself, then humans, then the other robots (masked if gone)."""
    others = np.zeros((slots, HUMAN_STATE_DIM), dtype=np.float32)
    mask = np.zeros(slots, dtype=np.float32)
    n, k = len(humans), len(robots)
    if n:
        others[:n, 0:2] = humans.position
        others[:n, 2:4] = humans.velocity
        others[:n, 4] = humans.radius
        mask[:n] = 1.0
    if k > 1:
        other = [j for j in range(k) if j != index and robot_active[j]]
        rows = [n + m for m, j in enumerate(j for j in range(k) if j != index) if robot_active[j]]
        others[rows, 0:2] = robots.position[other]
        others[rows, 2:4] = robots.velocity[other]
        others[rows, 4] = robots.radius[other]
        mask[rows] = 1.0
    robot = np.empty(ROBOT_STATE_DIM, dtype=np.float32)
    robot[0:2] = robots.position[index]
    robot[2:4] = robots.velocity[index]
    robot[4] = robots.radius[index]
    robot[5:7] = robots.goal[index]
    robot[7] = robots.v_pref[index]
    robot[8] = robots.theta[index]
    return {"robot": robot, "humans": others, "mask": mask}
