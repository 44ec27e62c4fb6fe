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
    """Observation of robot ``index``: itself, then humans, then the other robots (masked if gone).

    Built from the states' Python values in one array of ``dtype`` (the robot row, then the
    ``slots`` rows of others); ``robot`` and ``humans`` are views of it, new on every call, so an
    observation never changes after it is returned.
    """
    n, k = len(humans), len(robots)
    position, velocity, radius = robots.position.tolist(), robots.velocity.tolist(), robots.radius.tolist()
    flat = [*position[index], *velocity[index], radius[index], *robots.goal.tolist()[index],
            robots.v_pref.tolist()[index], robots.theta.tolist()[index]]
    mask = [1.0] * n
    for (x, y), (u, w), r in zip(humans.position.tolist(), humans.velocity.tolist(), humans.radius.tolist()):
        flat += (x, y, u, w, r)
    if k > 1:
        active = robot_active.tolist()
        for j, ((x, y), (u, w), r) in enumerate(zip(position, velocity, radius)):
            if j != index:
                flat += (x, y, u, w, r) if active[j] else _EMPTY_ROW
                mask.append(1.0 if active[j] else 0.0)
    pad = slots - len(mask)
    if pad:
        flat += _EMPTY_ROW * pad
        mask += [0.0] * pad
    block = np.array(flat, dtype=dtype)
    return {"robot": block[:ROBOT_STATE_DIM], "humans": block[ROBOT_STATE_DIM:].reshape(slots, HUMAN_STATE_DIM),
            "mask": np.array(mask, dtype=dtype)}


_EMPTY_ROW = (0.0,) * HUMAN_STATE_DIM
