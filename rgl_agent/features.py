"""State features of the baselines: the robot-centric transform and the LM-SARL local map.

Everything is vectorised in torch over a batch of states and over humans. A *state* here is the
world-frame observation layout of ``crowdnav_env`` (docs/env.md, "Observation"):

- ``robot`` (B, 9): px, py (m), vx, vy (m/s), radius (m), gx, gy (m), v_pref (m/s), theta (rad);
- ``humans`` (B, N, 5): px, py (m), vx, vy (m/s), radius (m);
- ``mask`` (B, N): 1.0 for a real human, 0.0 for padding.

Padded humans produce features too (the networks mask them out), but they never enter another
human's local map.
"""

from __future__ import annotations

import numpy as np
import torch

from crowdnav_env.geometry import array_namespace
from crowdnav_env.obstacle_geometry import segment_offsets

__all__ = [
    "SELF_DIM",
    "HUMAN_DIM",
    "JOINT_DIM",
    "LOCAL_MAP_CELLS",
    "LOCAL_MAP_CHANNELS",
    "LOCAL_MAP_DIM",
    "OBSTACLE_DIM",
    "OBSTACLE_DISTANCE",
    "obstacle_features",
    "robot_frame_features",
    "robot_frame",
    "humans_to_robot_frame",
    "humans_from_robot_frame",
    "robot_centric",
    "local_map",
]

#: Robot-centric self features: dg, v_pref, theta, radius, vx', vy'.
SELF_DIM = 6
#: Robot-centric per-human features: px1', py1', vx1', vy1', radius1, da, radius_sum.
HUMAN_DIM = 7
#: Both, the 13 features of one (robot, human) pair in the original order.
JOINT_DIM = SELF_DIM + HUMAN_DIM
LOCAL_MAP_CELLS = 4
LOCAL_MAP_CHANNELS = 3
LOCAL_MAP_DIM = LOCAL_MAP_CHANNELS * LOCAL_MAP_CELLS * LOCAL_MAP_CELLS  # 48
#: Robot-centric per-edge features of an obstacle node: x1', y1', x2', y2' (both endpoints), cx', cy'
#: (the edge's closest point to the robot), distance (robot centre to the edge), clearance (distance
#: minus the robot's radius), all in m.
OBSTACLE_DIM = 8
#: Index of the centre-to-edge distance among the :data:`OBSTACLE_DIM` features (the sensing range reads it).
OBSTACLE_DISTANCE = 6


def robot_frame_features(
    robot: torch.Tensor, humans: torch.Tensor, unicycle: bool = False
) -> tuple[torch.Tensor, torch.Tensor]:
    """The robot-centric transform of CN's ``rotate``, split into self and per-human parts.

    The frame has its origin at the robot and its x axis from the robot to its goal
    (rot = atan2(gy - py, gx - px)).

    robot: (B, 9). humans: (B, N, 5). unicycle: theta feature is theta - rot (else 0). Torch
    tensors, or float32 NumPy arrays (the planner's single-observation search; the same
    arithmetic, NumPy's atan2 / cos / sin).
    Returns ``self_feats`` (B, 6) = dg, v_pref, theta, radius, vx', vy' and ``human_feats``
    (B, N, 7) = px1', py1', vx1', vy1', radius1, da (centre distance, m), radius_sum (m).
    """
    xp = array_namespace(robot)
    atan2 = torch.atan2 if xp is torch else np.arctan2
    px, py, vx, vy, r = robot[:, 0], robot[:, 1], robot[:, 2], robot[:, 3], robot[:, 4]
    dx, dy = robot[:, 5] - px, robot[:, 6] - py
    rot = atan2(dy, dx)
    c, s = xp.cos(rot), xp.sin(rot)
    dg = xp.sqrt(dx * dx + dy * dy)
    theta = robot[:, 8] - rot if unicycle else xp.zeros_like(dg)
    self_feats = xp.stack([dg, robot[:, 7], theta, r, vx * c + vy * s, vy * c - vx * s], -1)

    c, s = c[:, None], s[:, None]
    hx, hy = humans[..., 0] - px[:, None], humans[..., 1] - py[:, None]
    hvx, hvy, hr = humans[..., 2], humans[..., 3], humans[..., 4]
    human_feats = xp.stack(
        [
            hx * c + hy * s,
            hy * c - hx * s,
            hvx * c + hvy * s,
            hvy * c - hvx * s,
            hr,
            xp.sqrt(hx * hx + hy * hy),
            hr + r[:, None],
        ],
        -1,
    )
    return self_feats, human_feats


def robot_frame(robot: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The robot-centric frame of :func:`robot_frame_features`: robot (B, 9) -> origin (B, 2) (the
    robot's world position, m) and cos, sin (B,) of its x axis's world angle (robot to goal).
    Torch tensors or float32 NumPy arrays (the NumPy search's obstacle nodes), as there."""
    xp = array_namespace(robot)
    atan2 = torch.atan2 if xp is torch else np.arctan2
    dx, dy = robot[:, 5] - robot[:, 0], robot[:, 6] - robot[:, 1]
    rot = atan2(dy, dx)
    return robot[:, 0:2], xp.cos(rot), xp.sin(rot)


def humans_to_robot_frame(robot: torch.Tensor, humans: torch.Tensor) -> torch.Tensor:
    """World-frame human states (B, N, 5) -> the same states in the robot-centric frame of
    ``robot`` (B, 9): px', py' (m, relative to the robot), vx', vy' (m/s, rotated), radius (m)."""
    origin, c, s = robot_frame(robot)
    c, s = c[:, None], s[:, None]
    hx, hy = humans[..., 0] - origin[:, None, 0], humans[..., 1] - origin[:, None, 1]
    vx, vy = humans[..., 2], humans[..., 3]
    return torch.stack([hx * c + hy * s, hy * c - hx * s, vx * c + vy * s, vy * c - vx * s, humans[..., 4]], dim=-1)


def humans_from_robot_frame(robot: torch.Tensor, humans: torch.Tensor) -> torch.Tensor:
    """The inverse of :func:`humans_to_robot_frame`: robot-centric human states (B, N, 5) in the
    frame of ``robot`` (B, 9) -> world-frame states (B, N, 5)."""
    origin, c, s = robot_frame(robot)
    c, s = c[:, None], s[:, None]
    x, y, vx, vy = humans[..., 0], humans[..., 1], humans[..., 2], humans[..., 3]
    return torch.stack([origin[:, None, 0] + x * c - y * s, origin[:, None, 1] + x * s + y * c,
                        vx * c - vy * s, vx * s + vy * c, humans[..., 4]], dim=-1)


def obstacle_features(robot: torch.Tensor, edges: torch.Tensor) -> torch.Tensor:
    """The :data:`OBSTACLE_DIM` features of obstacle edges seen from robot states, in the
    robot-centric frame of :func:`robot_frame_features` (origin at the robot, x axis towards its goal).

    robot (B, 9); edges (B, O, 4) x1, y1, x2, y2 (m, world frame), or (1, O, 4) edges shared by the B
    states -> (B, O, 8): x1', y1', x2', y2', cx', cy' (closest point,
    :func:`crowdnav_env.obstacle_geometry.segment_offsets`), distance, clearance (distance - robot
    radius). Padding rows give features too (the graph masks them). Torch tensors or float32 NumPy
    arrays (the NumPy search's kernels), the same arithmetic."""
    xp = array_namespace(robot)
    origin, c, s = robot_frame(robot)
    c, s = c[:, None], s[:, None]
    o = origin[:, None, :]
    offset = segment_offsets(o, edges)  # closest point -> robot
    dist = xp.sqrt(offset[..., 0] ** 2 + offset[..., 1] ** 2)

    def rotate(x: torch.Tensor, y: torch.Tensor) -> list[torch.Tensor]:
        return [x * c + y * s, y * c - x * s]

    return xp.stack(
        [
            *rotate(edges[..., 0] - o[..., 0], edges[..., 1] - o[..., 1]),
            *rotate(edges[..., 2] - o[..., 0], edges[..., 3] - o[..., 1]),
            *rotate(-offset[..., 0], -offset[..., 1]),
            dist,
            dist - robot[:, None, 4],
        ],
        -1,
    )


def robot_centric(robot: torch.Tensor, humans: torch.Tensor, unicycle: bool = False) -> torch.Tensor:
    """The 13 features per (robot, human) pair, in the order of docs/agents.md: (B, N, 13)."""
    self_feats, human_feats = robot_frame_features(robot, humans, unicycle)
    n = humans.shape[1]
    return torch.cat([self_feats[:, None, :].expand(-1, n, -1), human_feats], dim=-1)


def local_map(
    humans: torch.Tensor, mask: torch.Tensor, cell_size: float = 1.0, cell_num: int = LOCAL_MAP_CELLS
) -> torch.Tensor:
    """LM-SARL's local map of every human: (B, N, 3 * cell_num**2).

    For human i, a cell_num x cell_num grid of ``cell_size`` m cells centred on it, in a frame
    whose x axis is i's velocity direction (world x when i stands still). Each cell holds
    [occupancy (1 if any other real human's centre is in it), mean vx, mean vy of those humans,
    their velocities expressed in i's frame (m/s)], 0 for an empty cell.

    Layout (channel-major): value ``c * cell_num**2 + iy * cell_num + ix`` is channel c
    (0 occupancy, 1 vx, 2 vy) of the cell with column ix (along i's heading, 0 = behind) and
    row iy (0 = right-hand side), so ``out.view(B, N, 3, cell_num, cell_num)[..., c, iy, ix]``.
    The originals interleaved the channels per cell and indexed them inconsistently; here each
    channel has its own block. Padded humans (mask 0) are never counted and get an all-zero map.
    """
    b, n, _ = humans.shape
    pos, vel = humans[..., 0:2], humans[..., 2:4]
    heading = torch.atan2(vel[..., 1], vel[..., 0])  # (B, N); atan2(0, 0) = 0
    c, s = torch.cos(heading)[:, :, None], torch.sin(heading)[:, :, None]  # (B, N, 1): frame of i
    rel = pos[:, None, :, :] - pos[:, :, None, :]  # (B, i, j, 2): j relative to i
    x = rel[..., 0] * c + rel[..., 1] * s
    y = rel[..., 1] * c - rel[..., 0] * s
    vx = vel[:, None, :, 0] * c + vel[:, None, :, 1] * s
    vy = vel[:, None, :, 1] * c - vel[:, None, :, 0] * s
    ix = torch.floor(x / cell_size + cell_num / 2)
    iy = torch.floor(y / cell_size + cell_num / 2)
    real = mask > 0.5
    not_self = ~torch.eye(n, dtype=torch.bool, device=humans.device)
    valid = (ix >= 0) & (ix < cell_num) & (iy >= 0) & (iy < cell_num) & not_self & real[:, None, :] & real[:, :, None]
    cell = (iy * cell_num + ix).clamp(0, cell_num * cell_num - 1).long()
    onehot = torch.nn.functional.one_hot(cell, cell_num * cell_num).to(humans.dtype)
    onehot = onehot * valid[..., None].to(humans.dtype)  # (B, i, j, cells)
    count = onehot.sum(dim=2)  # (B, i, cells)
    denom = count.clamp(min=1.0)
    mean_vx = (onehot * vx[..., None]).sum(dim=2) / denom
    mean_vy = (onehot * vy[..., None]).sum(dim=2) / denom
    occupancy = (count > 0).to(humans.dtype)
    return torch.cat([occupancy, mean_vx, mean_vy], dim=-1)
