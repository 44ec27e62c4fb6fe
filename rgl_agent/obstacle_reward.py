"""The planner's reward model in worlds with static obstacles: the env's own rule on predicted steps.

The env (``crowdnav_env.sim``) measures the robot's swept disc against every obstacle edge with
:func:`crowdnav_env.obstacle_geometry.path_clearance` (exact, float64) and feeds the reward the
agents' distance unless the obstacle gap is negative: touching an obstacle is a collision, and the
discomfort term reads the humans (and other robots) only. The planner applies the same rule to each
candidate action's straight step p -> p + v dt with
:func:`~crowdnav_env.obstacle_geometry.paths_clearance`, the same geometry batched, on the CPU in
float64 in every search path (torch reference, lean torch, NumPy), so all of them see the same
obstacle gaps bit for bit.
"""

from __future__ import annotations

import numpy as np

from crowdnav_env.geometry import array_namespace
from crowdnav_env.obstacle_geometry import paths_clearance, segment_offsets

__all__ = ["contact_gaps", "obstacle_gaps", "reward_distance"]

_NEG_TINY = -np.finfo(np.float32).tiny


def obstacle_gaps(start: np.ndarray, end: np.ndarray, radius: np.ndarray, edges: np.ndarray,
                  edge_real: np.ndarray | None) -> np.ndarray:
    """Smallest gap in m (float64) between each candidate step's swept robot disc and the obstacle
    edges of its node: start (M, 2) robot positions, end (M, K, 2) end positions p + v dt, radius
    (M,) m, edges (M, O, 4) (x1, y1, x2, y2, m) or (1, O, 4) shared by all nodes, edge_real (M, O)
    or (1, O) bool (None: all real). Returns (M, K); ``inf`` with no real edge."""
    real = None if edge_real is None else edge_real[:, None, :]
    return paths_clearance(start[:, None, :], end, radius[:, None], edges[:, None], real)


def contact_gaps(start: np.ndarray, end: np.ndarray, radius: np.ndarray, edges: np.ndarray,
                 edge_real: np.ndarray | None) -> np.ndarray:
    """:func:`obstacle_gaps` where it is negative (a contact: exactly the same number), and a number
    >= 0 elsewhere (not necessarily the gap), which is all the reward reads; same arguments.

    Skips the edges out of every step's reach: an edge farther from a node's start position than
    radius + the node's longest step cannot be touched by any of its steps (every point of a step is
    within that distance of the start), so the search tests only the few edges near the robot."""
    start = np.asarray(start, np.float64)
    reach = np.sqrt(((np.asarray(end, np.float64) - start[:, None, :]) ** 2).sum(-1)).max(axis=-1, initial=0.0)
    reach += np.asarray(radius, np.float64) + 1e-9  # 1 nm for the rounding of the distances
    edges = np.asarray(edges, np.float64)
    offset = segment_offsets(start[:, None, :], edges)  # (M, O, 2)
    near = np.hypot(offset[..., 0], offset[..., 1]) <= reach[:, None]
    if edge_real is not None:
        near &= edge_real
    columns = near.any(axis=0)
    if not columns.any():
        return np.full(np.broadcast_shapes(end.shape[:-1], (start.shape[0], 1)), np.inf)
    return obstacle_gaps(start, end, radius, edges[:, columns], near[:, columns])


def reward_distance(agent_dist, obstacle_gap: np.ndarray):
    """What the reward function reads, as the env: the agents' smallest distance ``agent_dist``
    (M, K) m (float32 NumPy array, or a torch tensor: the reference path keeps its autograd graph),
    or a negative number where the obstacle gap (M, K) float64 m is negative (a collision; its
    float32 value is kept below 0 so that rounding never makes it 0). Returns ``agent_dist`` itself
    where no step touches an obstacle."""
    hit = obstacle_gap < 0.0
    if not hit.any():
        return agent_dist
    contact = np.minimum(obstacle_gap.astype(np.float32), np.float32(_NEG_TINY))
    xp = array_namespace(agent_dist)
    if xp is np:
        return np.where(hit, contact, agent_dist)
    device = agent_dist.device
    return xp.where(xp.from_numpy(hit).to(device), xp.from_numpy(contact).to(device), agent_dist)
