"""Continuous-time geometry of moving discs (docs/env.md, "One step").

Both the simulator and the agents' planner decide collisions and the discomfort distance with
these functions, so the geometry is written once. Every function is vectorised over leading
axes with broadcasting and accepts NumPy arrays or PyTorch tensors (the planner's batches);
the result has the input's type.
"""

from __future__ import annotations

import math
import sys
from types import ModuleType

import numpy as np

__all__ = ["array_namespace", "min_center_distance", "min_boundary_distance", "smallest_gap"]


def array_namespace(x: object) -> ModuleType:
    """``torch`` for a PyTorch tensor, else ``numpy`` (torch is never imported here)."""
    torch = sys.modules.get("torch")
    if torch is not None and isinstance(x, torch.Tensor):
        return torch
    return np


def min_center_distance(rel_pos: np.ndarray, rel_vel: np.ndarray, duration: float) -> np.ndarray:
    """Smallest centre distance of two linearly moving points over t in [0, duration].

    rel_pos: (..., 2) position of B relative to A at t = 0, in m.
    rel_vel: (..., 2) velocity of B relative to A during the interval, in m/s.
    duration: interval length in s.
    Returns (...) distances in m: min over t of |rel_pos + t * rel_vel|.
    """
    xp = array_namespace(rel_pos)
    px, py = rel_pos[..., 0], rel_pos[..., 1]
    vx, vy = rel_vel[..., 0], rel_vel[..., 1]
    vv = vx * vx + vy * vy
    # Time of closest approach, clipped to the interval; a zero relative velocity keeps t = 0.
    if xp is np:  # the ufunc spelling: np.clip and np.where are slow on the env's tiny arrays
        t = np.divide(px * vx + py * vy, vv, out=np.zeros_like(vv), where=vv > 0.0)
        t = np.minimum(np.maximum(-t, 0.0), duration)
    else:
        t = xp.clamp(-(px * vx + py * vy) / xp.where(vv > 0.0, vv, 1.0), 0.0, duration)
    cx, cy = px + t * vx, py + t * vy
    return xp.sqrt(cx * cx + cy * cy)


def min_boundary_distance(
    pos_a: np.ndarray,
    vel_a: np.ndarray,
    radius_a: np.ndarray,
    pos_b: np.ndarray,
    vel_b: np.ndarray,
    radius_b: np.ndarray,
    duration: float,
) -> np.ndarray:
    """Smallest gap between the boundaries of discs A and B moving linearly for ``duration`` s.

    Positions (..., 2) in m at the start of the interval, velocities (..., 2) in m/s, radii (...)
    in m, all broadcast together. Returns (...) in m; negative means the discs overlap at some
    time in the interval (a collision), including when they pass through each other.
    """
    d = min_center_distance(pos_b - pos_a, vel_b - vel_a, duration)
    return d - radius_a - radius_b


def smallest_gap(
    x: float, y: float, vx: float, vy: float, radius: float, positions: list, velocities: list, radii: list,
    duration: float,
) -> float:
    """The smallest :func:`min_boundary_distance` between disc A and each other disc, in Python
    floats: the same operations in the same order, so bit for bit the array version's ``min``
    (for the simulator's few pairs per step, where NumPy's cost per call dominates).

    x, y (m), vx, vy (m/s), radius (m): disc A. positions, velocities: the other discs' (x, y) and
    (vx, vy) pairs; radii: their radii. Returns the gap in m (``inf`` with no other disc).
    """
    best = math.inf
    for (bx, by), (bvx, bvy), br in zip(positions, velocities, radii):
        px, py, wx, wy = bx - x, by - y, bvx - vx, bvy - vy
        vv = wx * wx + wy * wy
        t = 0.0
        if vv > 0.0:
            t = -(px * wx + py * wy) / vv
            t = 0.0 if t < 0.0 else (duration if t > duration else t)
        cx, cy = px + t * wx, py + t * wy
        gap = math.sqrt(cx * cx + cy * cy) - radius - br
        if gap < best:
            best = gap
    return best
