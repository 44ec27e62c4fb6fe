"""The observation builder shared by the Gymnasium and PettingZoo adapters.

An observation of robot i is a dict of fixed-shape float32 arrays (world frame):

- ``robot`` (9,): i's full state px, py (m), vx, vy (m/s), radius (m), gx, gy (m), v_pref (m/s),
  theta (rad).
- ``humans`` (slots, 5): observable states px, py, vx, vy, radius of the humans, then of the other
  robots (multi-robot env), then zero padding. Velocities are those of the last step.
- ``mask`` (slots,): 1.0 for a real agent, 0.0 for padding or a robot that has left.

``slots`` is at least 1, so an empty crowd keeps fixed, non-empty shapes (all masked out).

Worlds with static obstacles (``obstacle_slots > 0``) add two keys, absent elsewhere:

- ``obstacles`` (obstacle_slots, 4): every obstacle edge as a segment x1, y1, x2, y2 (m, world
  frame): polygon edges first, then walls, then zero padding.
- ``obstacle_mask`` (obstacle_slots,): 1.0 for a real edge, 0.0 for padding.

With ``legacy.float64_observations`` every array is float64 instead of float32.
"""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces

from .config import CrowdNavConfig
from .state import HUMAN_STATE_DIM, ROBOT_STATE_DIM, AgentArrays

__all__ = [
    "global_state",
    "observation_dtype",
    "observation_slots",
    "observation_space",
    "observe",
    "obstacle_arrays",
    "state_bounds",
    "state_space",
]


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
    from .generators import resolve_generator  # generators import the spawn code, which imports config only

    extent = resolve_generator(config).extent(config, v_max)
    return extent + v_max * config.time_limit + 1.0, v_max, r_max


def observation_dtype(config: CrowdNavConfig) -> type:
    """float32, or float64 with ``legacy.float64_observations``."""
    return np.float64 if config.legacy.float64_observations else np.float32


def observation_space(config: CrowdNavConfig, slots: int, obstacle_slots: int = 0) -> spaces.Dict:
    """The Dict space of :func:`observe` with finite bounds from :func:`state_bounds`."""
    p, v, r = state_bounds(config)
    dt = observation_dtype(config)
    robot_low = np.array([-p, -p, -v, -v, 0.0, -p, -p, 0.0, -math.pi], dtype=dt)
    robot_high = np.array([p, p, v, v, r, p, p, v, 2.0 * math.pi], dtype=dt)
    human_low = np.broadcast_to(np.array([-p, -p, -v, -v, 0.0], dtype=dt), (slots, HUMAN_STATE_DIM))
    human_high = np.broadcast_to(np.array([p, p, v, v, r], dtype=dt), (slots, HUMAN_STATE_DIM))
    keys = {
        "robot": spaces.Box(robot_low, robot_high, dtype=dt),
        "humans": spaces.Box(human_low.copy(), human_high.copy(), dtype=dt),
        "mask": spaces.Box(0.0, 1.0, (slots,), dt),
    }
    if obstacle_slots:
        keys["obstacles"] = spaces.Box(-p, p, (obstacle_slots, 4), dt)
        keys["obstacle_mask"] = spaces.Box(0.0, 1.0, (obstacle_slots,), dt)
    return spaces.Dict(keys)


def state_space(config: CrowdNavConfig, obstacle_slots: int = 0) -> spaces.Box:
    """The flat Box of :func:`global_state` (float32, or float64 with legacy float64 observations)."""
    p, v, r = state_bounds(config)
    dt = observation_dtype(config)
    agent_low = [-p, -p, -v, -v, 0.0, -p, -p, 0.0, -math.pi]
    agent_high = [p, p, v, v, r, p, p, v, 2.0 * math.pi]
    k, n = config.robot_num, config.human_num
    low = agent_low * (k + n) + [0.0] * k + [-p] * (4 * obstacle_slots) + [0.0]
    high = agent_high * (k + n) + [1.0] * k + [p] * (4 * obstacle_slots) + [config.time_limit]
    return spaces.Box(np.array(low, dtype=dt), np.array(high, dtype=dt), dtype=dt)


def global_state(
    robots: AgentArrays, humans: AgentArrays, robot_active: np.ndarray, obstacles: np.ndarray, time: float,
    dtype: type = np.float32,
) -> np.ndarray:
    """The whole world as one flat vector, for centralised critics: every robot's full state (K x 9:
    px, py, vx, vy, radius, gx, gy, v_pref, theta), every human's (N x 9, the same fields: the
    simulator knows the humans' goals), each robot's active flag (K), the padded obstacle edges
    (obstacle_slots x 4, absent in worlds without obstacles) and the clock in s (1). World frame, m,
    m/s, rad."""
    return np.concatenate(
        [robots.full_state().ravel(), humans.full_state().ravel(), robot_active.astype(np.float64),
         obstacles.ravel(), [time]]
    ).astype(dtype)


def obstacle_arrays(edges: np.ndarray, obstacle_slots: int, dtype: type = np.float32) -> dict[str, np.ndarray]:
    """The padded ``obstacles`` (obstacle_slots, 4) and ``obstacle_mask`` (obstacle_slots,) arrays of
    edges (M, 4), M <= obstacle_slots (fixed for an episode: build once per reset, copy per step)."""
    out = np.zeros((obstacle_slots, 4), dtype=dtype)
    mask = np.zeros(obstacle_slots, dtype=dtype)
    out[: edges.shape[0]] = edges
    mask[: edges.shape[0]] = 1.0
    return {"obstacles": out, "obstacle_mask": mask}


def observe(
    robots: AgentArrays, humans: AgentArrays, robot_active: np.ndarray, index: int, slots: int, dtype: type = np.float32
) -> dict[str, np.ndarray]:
    """Observation of robot ``index``: itself, then humans, then the other robots (masked if gone)."""
    others = np.zeros((slots, HUMAN_STATE_DIM), dtype=dtype)
    mask = np.zeros(slots, dtype=dtype)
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
    robot = np.empty(ROBOT_STATE_DIM, dtype=dtype)
    robot[0:2] = robots.position[index]
    robot[2:4] = robots.velocity[index]
    robot[4] = robots.radius[index]
    robot[5:7] = robots.goal[index]
    robot[7] = robots.v_pref[index]
    robot[8] = robots.theta[index]
    return {"robot": robot, "humans": others, "mask": mask}
