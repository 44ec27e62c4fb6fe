"""Exact geometry of discs against static obstacle edges (segments), vectorised with NumPy.

Obstacle edges are rows (x1, y1, x2, y2) in m. A robot moving linearly during a step sweeps a
capsule: the set of points within its radius of its path segment. It touches an obstacle when the
distance between its path segment and an obstacle edge is at most its radius, so the smallest gap
during the step is that segment-to-segment distance minus the radius: continuous in time, with
no sampling. Convex polygons enter through their edges (a disc starting outside a polygon can
only enter it by crossing an edge).
"""

from __future__ import annotations

import numpy as np

__all__ = ["inside_convex", "path_clearance", "point_segment_distance", "points_clearance"]


def point_segment_distance(points: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """(B, M) distances in m from points (B, 2) to edges (M, 4)."""
    a, b = edges[None, :, 0:2], edges[None, :, 2:4]
    ab = b - a
    ap = points[:, None, :] - a
    t = np.clip((ap * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-300), 0.0, 1.0)
    d = ap - t[..., None] * ab
    return np.hypot(d[..., 0], d[..., 1])


def _cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1]) - (a[..., 1] - o[..., 1]) * (b[..., 0] - o[..., 0])


def path_clearance(start: np.ndarray, end: np.ndarray, radius: float, edges: np.ndarray) -> float:
    """Smallest gap in m between a disc of ``radius`` moving from ``start`` to ``end`` (both (2,))
    and any edge (M, 4); negative when the swept disc touches an edge; ``inf`` with no edges."""
    if edges.shape[0] == 0:
        return float("inf")
    p, q = np.asarray(start, np.float64), np.asarray(end, np.float64)
    a, b = edges[:, 0:2], edges[:, 2:4]
    ends = np.stack([p, q])
    d = np.minimum(
        point_segment_distance(ends, edges).min(axis=0),
        point_segment_distance(np.concatenate([a, b]), np.concatenate([p, q])[None]).reshape(2, -1).min(axis=0),
    )
    # proper crossings of the path with an edge: distance 0
    d1, d2 = _cross(a, b, p[None]), _cross(a, b, q[None])
    d3, d4 = _cross(p[None], q[None], a), _cross(p[None], q[None], b)
    crossing = (d1 * d2 < 0.0) & (d3 * d4 < 0.0)
    d = np.where(crossing, 0.0, d)
    return float(d.min()) - float(radius)


def inside_convex(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """(B,) True where points (B, 2) lie inside or on the counter-clockwise convex polygon (V, 2)."""
    a = polygon[None, :, :]
    b = np.roll(polygon, -1, axis=0)[None, :, :]
    return (_cross(a, b, points[:, None, :]) >= 0.0).all(axis=1)


def points_clearance(points: np.ndarray, edges: np.ndarray, polygons: list[np.ndarray]) -> np.ndarray:
    """(B,) signed distance in m from points (B, 2) to the obstacles: the distance to the nearest
    edge, negated for a point inside a polygon; ``inf`` with no obstacles."""
    if edges.shape[0] == 0:
        return np.full(points.shape[0], np.inf)
    d = point_segment_distance(points, edges).min(axis=1)
    for poly in polygons:
        d = np.where(inside_convex(points, poly), -d, d)
    return d
