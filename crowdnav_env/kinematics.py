"""Robot kinematics and the discrete action set (docs/env.md, "Actions").

An *action* is what the policy outputs; a *velocity* is what the robot moves with during the
step. Holonomic robots: the action is a world-frame velocity (vx, vy) in m/s. Unicycle robots:
the action is (speed in m/s, heading change in rad); the heading turns first, then the robot
moves along it.

Discrete index order (81 actions, the original CrowdNav order): index 0 is the stop action;
index ``1 + h * 5 + s`` is heading number ``h`` (0..15) at speed number ``s`` (0..4).
Speeds are ``(exp((s + 1) / 5) - 1) / (e - 1) * v_pref`` = 0.129, 0.286, 0.478, 0.713, 1.0 m/s
for v_pref = 1. Holonomic headings are ``h * 22.5`` degrees in the world frame; unicycle heading
changes are 16 values evenly spaced in [-60, +60] degrees.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "N_SPEEDS",
    "N_HEADINGS",
    "N_ACTIONS",
    "UNICYCLE_MAX_TURN",
    "speed_samples",
    "heading_samples",
    "action_table",
    "action_to_velocity",
    "action_to_velocity_rows",
    "normalized_to_action",
    "action_to_normalized",
]

N_SPEEDS = 5
N_HEADINGS = 16
N_ACTIONS = 1 + N_SPEEDS * N_HEADINGS
UNICYCLE_MAX_TURN = math.pi / 3  # rad, largest heading change of one unicycle step


def speed_samples(v_pref: float) -> np.ndarray:
    """The 5 exponentially spaced speeds in m/s, shape (5,)."""
    i = np.arange(N_SPEEDS, dtype=np.float64)
    return (np.exp((i + 1) / N_SPEEDS) - 1.0) / (math.e - 1.0) * v_pref


def heading_samples(kinematics: str) -> np.ndarray:
    """The 16 headings (holonomic, world frame) or heading changes (unicycle), rad, shape (16,)."""
    if kinematics == "holonomic":
        return np.arange(N_HEADINGS, dtype=np.float64) * (2.0 * math.pi / N_HEADINGS)
    if kinematics == "unicycle":
        return np.linspace(-UNICYCLE_MAX_TURN, UNICYCLE_MAX_TURN, N_HEADINGS)
    raise ValueError(f"kinematics must be 'holonomic' or 'unicycle', got {kinematics!r}")


def action_table(kinematics: str, v_pref: float) -> np.ndarray:
    """All 81 discrete actions as continuous actions, shape (81, 2), float64.

    Holonomic rows are (vx, vy) in m/s; unicycle rows are (speed m/s, heading change rad).
    """
    speeds = speed_samples(v_pref)
    headings = heading_samples(kinematics)
    h, s = np.meshgrid(headings, speeds, indexing="ij")  # (16, 5): heading-major order
    h, s = h.reshape(-1), s.reshape(-1)
    table = np.zeros((N_ACTIONS, 2), dtype=np.float64)
    if kinematics == "holonomic":
        table[1:, 0] = s * np.cos(h)
        table[1:, 1] = s * np.sin(h)
    else:
        table[1:, 0] = s
        table[1:, 1] = h
    return table


def action_to_velocity(
    kinematics: str, action: np.ndarray, theta: np.ndarray, v_pref: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Map continuous actions to world-frame velocities and new headings.

    action: (..., 2) holonomic (vx, vy) or unicycle (speed, heading change).
    theta: (...) current headings in rad. v_pref: (...) preferred speeds in m/s.
    Returns (velocity (..., 2) in m/s, new theta (...)). A holonomic command faster than
    v_pref is scaled down to v_pref (the robot's speed limit); holonomic robots keep their
    heading, as in the original code (the same ``theta`` object is returned).
    """
    action = np.asarray(action, dtype=np.float64)
    if kinematics == "holonomic":
        speed = np.hypot(action[..., 0], action[..., 1])
        too_fast = speed > v_pref
        if not too_fast.any():
            return action.copy(), theta
        scale = np.where(too_fast, v_pref / np.maximum(speed, 1e-12), 1.0)
        return action * scale[..., None], theta
    new_theta = np.mod(theta + action[..., 1], 2.0 * math.pi)
    speed = action[..., 0]
    velocity = np.stack([speed * np.cos(new_theta), speed * np.sin(new_theta)], axis=-1)
    return velocity, new_theta


#: A command whose squared length is below (v_pref * (1 - _CERTAIN))^2 is within the speed limit
#: whatever the rounding of hypot and of the square (a few ulp), so np.hypot runs only for the rest.
_CERTAIN = 1e-9


def action_to_velocity_rows(kinematics: str, actions: list, theta: list, v_pref: list) -> tuple[list, list]:
    """:func:`action_to_velocity` on Python lists: actions, K (a0, a1) pairs; theta and v_pref, K
    floats. Returns (K (vx, vy) pairs, K headings), bit for bit the numbers of the array version
    (holonomic: scalar arithmetic, ``np.hypot`` only for commands near or above v_pref; the same
    ``theta`` list is returned; unicycle: the array version itself)."""
    if kinematics != "holonomic":
        velocity, new_theta = action_to_velocity(
            kinematics, np.array(actions, dtype=np.float64).reshape(-1, 2), np.array(theta, dtype=np.float64),
            np.array(v_pref, dtype=np.float64),
        )
        return velocity.tolist(), new_theta.tolist()
    out = []
    for (ax, ay), vp in zip(actions, v_pref):
        bound = vp * (1.0 - _CERTAIN)
        if ax * ax + ay * ay >= bound * bound:
            speed = float(np.hypot(ax, ay))
            if speed > vp:
                scale = vp / (speed if speed > 1e-12 else 1e-12)
                ax, ay = ax * scale, ay * scale
        out.append((ax, ay))
    return out, theta


def normalized_to_action(kinematics: str, command: np.ndarray, v_pref: float) -> np.ndarray:
    """Map a normalised continuous command in [-1, 1]^2 (the env's continuous action space) to a
    physical action. Holonomic: (vx, vy) = command * v_pref. Unicycle: speed =
    (command[0] + 1) / 2 * v_pref, heading change = command[1] * pi / 3."""
    command = np.asarray(command, dtype=np.float64)
    if kinematics == "holonomic":
        return command * v_pref
    return np.stack([(command[..., 0] + 1.0) * 0.5 * v_pref, command[..., 1] * UNICYCLE_MAX_TURN], axis=-1)


def action_to_normalized(kinematics: str, action: np.ndarray, v_pref: float) -> np.ndarray:
    """Inverse of :func:`normalized_to_action`: a physical action (..., 2) as the env's
    continuous command in [-1, 1]^2 (for policies that act on a continuous action space)."""
    action = np.asarray(action, dtype=np.float64)
    if kinematics == "holonomic":
        return action / v_pref
    return np.stack([2.0 * action[..., 0] / v_pref - 1.0, action[..., 1] / UNICYCLE_MAX_TURN], axis=-1)
