"""The world geometry in a ``pymunk`` space.

Every agent is a kinematic body with a circle shape of its radius; static obstacles (segments
and polygons) are static shapes of the same space. The simulator moves the bodies after each
step. Within a step, contacts are decided in continuous time: disc against disc by the closed
form of :mod:`crowdnav_env.geometry`, disc against static geometry by pymunk's swept-circle
segment query (the simulator evaluates that closed form for its few pairs in Python floats,
:func:`~crowdnav_env.geometry.smallest_gap`). The space is rebuilt on reset, so radii are never stale.
"""

from __future__ import annotations

import math

import numpy as np
import pymunk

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
        self._bodies: list[pymunk.Body] = []
        self._pending: np.ndarray | None = None
        self.shapes: list[pymunk.Circle] = []
        for r in self.radii.tolist():
            body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            shape = pymunk.Circle(body, r)
            shape.filter = pymunk.ShapeFilter(categories=_AGENT_CATEGORY)
            self.space.add(body, shape)
            self._bodies.append(body)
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
    def sync(self, *positions: np.ndarray) -> None:
        """Set the agents' positions: arrays (m_i, 2) in m whose rows, in order, are the n agents.
        The bodies move lazily, before the next query or read of :attr:`bodies`, so steps that
        never consult pymunk do not pay for it. The arrays must not be modified in place later."""
        self._pending = positions

    def _flush(self) -> None:
        if self._pending is not None:
            rows = [p for block in self._pending for p in block.tolist()]
            for body, p in zip(self._bodies, rows):
                body.position = p
            self._pending = None

    @property
    def bodies(self) -> list[pymunk.Body]:
        """The agents' kinematic bodies, at the last synced positions."""
        self._flush()
        return self._bodies

    # ------------------------------------------------------------------ queries
    def static_clearance(self, position: np.ndarray, velocity: np.ndarray, radius: float, duration: float) -> float:
        """Smallest gap (m) between a disc swept from position along velocity * duration and the
        static geometry: negative (-radius) when the swept disc touches it, ``inf`` when there is
        none. Gaps of a non-touching disc are measured at the end points only."""
        if not self._static:
            return math.inf
        self._flush()
        start = (float(position[0]), float(position[1]))
        end = (start[0] + float(velocity[0]) * duration, start[1] + float(velocity[1]) * duration)
        only_static = pymunk.ShapeFilter(mask=_STATIC_CATEGORY)
        if self.space.segment_query_first(start, end, radius, only_static) is not None:
            return -radius
        gaps = []
        for p in (start, end):
            hit = self.space.point_query_nearest(p, 1e9, only_static)
            if hit is not None:
                gaps.append(hit.distance - radius)
        return min(gaps) if gaps else math.inf
