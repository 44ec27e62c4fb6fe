"""The world geometry in a ``pymunk`` space.

Every agent is a kinematic body with a circle shape of its radius; static obstacles (segments
and polygons) are static shapes of the same space. The simulator moves the bodies after each
step. Within a step, contacts are decided in continuous time: disc against disc by the closed
form of :mod:`crowdnav_env.geometry`, disc against static geometry by pymunk's swept-circle
segment query. The space is rebuilt on reset, so radii are never stale.
"""

from __future__ import annotations

import math

import numpy as np
import pymunk

from .geometry import min_boundary_distance

__all__ = ["World"]

_AGENT_CATEGORY = 0b01
_STATIC_CATEGORY = 0b10


class World:
    """A pymunk space holding ``n`` agent discs and any static obstacles.

    radii: (n,) agent radii in m, fixed for the episode.
    """

    def __init__(self, radii: np.ndarray) -> None:
        self.space = pymunk.Space()
        self.radii = np.asarray(radii, dtype=np.float64).copy()
        self.bodies: list[pymunk.Body] = []
        self.shapes: list[pymunk.Circle] = []
        for r in self.radii.tolist():
            body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            shape = pymunk.Circle(body, r)
            shape.filter = pymunk.ShapeFilter(categories=_AGENT_CATEGORY)
            self.space.add(body, shape)
            self.bodies.append(body)
            self.shapes.append(shape)
        self._static: list[pymunk.Shape] = []

    # ------------------------------------------------------------------ static geometry
    def add_segment(self, a: tuple[float, float], b: tuple[float, float]) -> None:
        """A static wall from a to b (m), zero thickness."""
        shape = pymunk.Segment(self.space.static_body, a, b, 0.0)
        shape.filter = pymunk.ShapeFilter(categories=_STATIC_CATEGORY)
        self.space.add(shape)
        self._static.append(shape)

    def add_polygon(self, vertices: list[tuple[float, float]]) -> None:
        """A static convex polygon (m), vertices in either winding order."""
        shape = pymunk.Poly(self.space.static_body, vertices)
        shape.filter = pymunk.ShapeFilter(categories=_STATIC_CATEGORY)
        self.space.add(shape)
        self._static.append(shape)

    @property
    def has_static(self) -> bool:
        return bool(self._static)

    # ------------------------------------------------------------------ motion
    def sync(self, positions: np.ndarray) -> None:
        """Move the agent bodies to positions (n, 2) in m."""
        for body, p in zip(self.bodies, positions.tolist()):
            body.position = p

    # ------------------------------------------------------------------ queries
    def agent_clearance(
        self, positions: np.ndarray, velocities: np.ndarray, index: int, others: np.ndarray, duration: float
    ) -> np.ndarray:
        """Smallest boundary gap (m) of agent ``index`` to each agent in ``others`` (indices)
        while all move linearly with ``velocities`` (n, 2) for ``duration`` s; negative is contact."""
        return min_boundary_distance(
            positions[index], velocities[index], self.radii[index],
            positions[others], velocities[others], self.radii[others], duration,
        )

    def static_clearance(self, position: np.ndarray, velocity: np.ndarray, radius: float, duration: float) -> float:
        """Smallest gap (m) between a disc swept from position along velocity * duration and the
        static geometry: negative (-radius) when the swept disc touches it, ``inf`` when there is
        none. Gaps of a non-touching disc are measured at the end points only."""
        if not self._static:
            return math.inf
        start = (float(position[0]), float(position[1]))
        end = (start[0] + float(velocity[0]) * duration, start[1] + float(velocity[1]) * duration)
        only_static = pymunk.ShapeFilter(mask=_STATIC_CATEGORY)
        if self.space.segment_query_first(start, end, radius, only_static) is not None:
            return -radius
        gaps = []
        for p in (start, end):
            hit = self.space.point_query_nearest(p, math.inf, only_static)
            if hit is not None:
                gaps.append(hit.distance - radius)
        return min(gaps) if gaps else math.inf
