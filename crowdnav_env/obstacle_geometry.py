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

from .geometry import array_namespace

__all__ = ["inside_convex", "path_clearance", "paths_clearance", "point_segment_distance", "points_clearance",
           "segment_offsets"]


def segment_offsets(points, edges):
    """The vector in m from each edge's closest point to each point: points (..., 2) and edges
    (..., 4) (x1, y1, x2, y2) broadcast together -> (..., 2); its length is the point-to-segment
    distance. NumPy arrays or PyTorch tensors (the agents' obstacle features); a zero-length edge
    is its first endpoint."""
    xp = array_namespace(points)
    a, b = edges[..., 0:2], edges[..., 2:4]
    ab = b - a
    ap = points - a
    if xp is np:
        # float32 (the agents' NumPy kernels): 1e-300 would round to 0 there, as for tensors below
        floor = np.finfo(np.float32).tiny if ab.dtype == np.float32 else 1e-300
        t = np.clip((ap * ab).sum(-1) / np.maximum((ab * ab).sum(-1), floor), 0.0, 1.0)
    else:  # float32 tensors: 1e-300 would round to 0 (and 0 / 0 to NaN) there
        t = ((ap * ab).sum(-1) / (ab * ab).sum(-1).clamp(min=xp.finfo(ab.dtype).tiny)).clamp(0.0, 1.0)
    return ap - t[..., None] * ab


def point_segment_distance(points: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """(B, M) distances in m from points (B, 2) to edges (M, 4)."""
    d = segment_offsets(points[:, None, :], edges[None, :, :])
    return np.hypot(d[..., 0], d[..., 1])


def _cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1]) - (a[..., 1] - o[..., 1]) * (b[..., 0] - o[..., 0])


def path_clearance(start: np.ndarray, end: np.ndarray, radius: float, edges: np.ndarray) -> float:
    """Smallest gap in m between a disc of ``radius`` moving from ``start`` to ``end`` (both (2,))
    and any edge (M, 4); negative when the swept disc touches an edge; ``inf`` with no edges."""
    if edges.shape[0] == 0:
        return float("inf")
    p, q = np.asarray(start, np.float64), np.asarray(end, np.float64)
    return float(_edge_clearance(p[None], q[None], edges).min()) - float(radius)


def paths_clearance(start: np.ndarray, end: np.ndarray, radius: np.ndarray, edges: np.ndarray,
                    edge_real: np.ndarray | None = None) -> np.ndarray:
    """:func:`path_clearance` of many paths at once, in float64: discs of ``radius`` (...) m moving
    from ``start`` to ``end`` (..., 2) against edges (..., M, 4) (x1, y1, x2, y2, m), all leading
    axes broadcast together; ``edge_real`` (..., M) bool leaves out padding edges. Returns (...)
    gaps in m, negative where the swept disc touches an edge, ``inf`` with no (real) edge. Each
    path's number equals :func:`path_clearance` on its real edges bit for bit (the same
    operations per edge, and a min)."""
    p = np.asarray(start, np.float64)[..., None, :]
    q = np.asarray(end, np.float64)[..., None, :]
    edges = np.asarray(edges, np.float64)
    d = _edge_clearance(p, q, edges)  # (..., M)
    if edge_real is not None:
        d = np.where(edge_real, d, np.inf)
    lead = np.broadcast_shapes(p.shape[:-2], q.shape[:-2], np.shape(radius), edges.shape[:-2])
    if d.shape[-1] == 0:
        return np.full(lead, np.inf)
    return np.broadcast_to(d.min(axis=-1) - np.asarray(radius, np.float64), lead)


def _edge_clearance(p: np.ndarray, q: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Distance in m between the path segment p -> q ((..., 2), or (..., 1, 2) against several
    edges) and each edge (..., M, 4), broadcast: (..., M); 0 where they cross."""
    a, b = edges[..., 0:2], edges[..., 2:4]
    ends = np.stack(np.broadcast_arrays(p, q))  # (2, ..., 2): both ends of the path, one product each
    path = np.concatenate(list(ends), axis=-1)  # the path as an "edge"
    d = np.minimum(_distance(ends, edges).min(axis=0), _distance(np.stack([a, b]), path).min(axis=0))
    # proper crossings of the path with an edge: distance 0
    d1, d2 = _cross(a, b, p), _cross(a, b, q)
    d3, d4 = _cross(p, q, a), _cross(p, q, b)
    crossing = (d1 * d2 < 0.0) & (d3 * d4 < 0.0)
    return np.where(crossing, 0.0, d)


def _distance(points: np.ndarray, edges: np.ndarray) -> np.ndarray:
    d = segment_offsets(points, edges)
    return np.hypot(d[..., 0], d[..., 1])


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
