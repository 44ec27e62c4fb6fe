"""A scenario: the complete initial state of one episode, as typed, frozen, validated data.

A :class:`Scenario` holds every robot's start, goal and heading, every human as an explicit
(start, goal, radius, v_pref), and the static obstacles: convex polygons (vertex lists) and
segments (walls of zero thickness). World frame, metres, m/s, radians. Scenario generators
(:mod:`crowdnav_env.generators`) draw one from an RNG; ``env.reset(options={"scenario": s})``
runs exactly ``s``; ``to_json`` / ``from_json`` round-trip it losslessly (floats are written with
``repr`` precision, so the episode replays bit for bit). See docs/worlds.md.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["HumanSpec", "RobotSpec", "Scenario", "ScenarioError", "polygon_edges"]

Point = tuple[float, float]


class ScenarioError(ValueError):
    """A scenario value is unusable; the message names it and what is valid."""


def _point(name: str, value: Any) -> Point:
    try:
        x, y = value
        x, y = float(x), float(y)
    except (TypeError, ValueError) as exc:
        raise ScenarioError(f"{name} must be a pair of finite numbers (m), got {value!r}") from exc
    if not (math.isfinite(x) and math.isfinite(y)):
        raise ScenarioError(f"{name} must be a pair of finite numbers (m), got {value!r}")
    return (x, y)


def _positive(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ScenarioError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


def _cross(o: Point, a: Point, b: Point) -> float:
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


@dataclass(frozen=True)
class RobotSpec:
    """One robot's start and goal (m) and initial heading theta (rad). Its radius and v_pref are
    the config's ``robot_radius`` and ``robot_v_pref``."""

    start: Point
    goal: Point
    theta: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", _point("robot start", self.start))
        object.__setattr__(self, "goal", _point("robot goal", self.goal))
        if isinstance(self.theta, bool) or not isinstance(self.theta, (int, float)) or not math.isfinite(self.theta):
            raise ScenarioError(f"robot theta must be a finite number (rad), got {self.theta!r}")
        object.__setattr__(self, "theta", float(self.theta))


@dataclass(frozen=True)
class HumanSpec:
    """One human: start and goal (m), radius (m), preferred speed v_pref (m/s)."""

    start: Point
    goal: Point
    radius: float
    v_pref: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", _point("human start", self.start))
        object.__setattr__(self, "goal", _point("human goal", self.goal))
        object.__setattr__(self, "radius", _positive("human radius", self.radius))
        object.__setattr__(self, "v_pref", _positive("human v_pref", self.v_pref))


def polygon_edges(vertices: tuple[Point, ...]) -> list[tuple[Point, Point]]:
    """The closed polygon's edges (a, b), in vertex order."""
    return [(vertices[i], vertices[(i + 1) % len(vertices)]) for i in range(len(vertices))]


@dataclass(frozen=True)
class Scenario:
    """The initial state of an episode.

    robots: one :class:`RobotSpec` per robot (robot 0 first). humans: one :class:`HumanSpec` per
    human. polygons: convex polygons, each a tuple of at least 3 vertices (m) in counter-clockwise
    order (clockwise input is reversed on construction; a non-convex or degenerate one raises).
    segments: walls ((x1, y1), (x2, y2)) in m, of non-zero length.
    """

    robots: tuple[RobotSpec, ...]
    humans: tuple[HumanSpec, ...] = ()
    polygons: tuple[tuple[Point, ...], ...] = ()
    segments: tuple[tuple[Point, Point], ...] = ()

    def __post_init__(self) -> None:
        robots = tuple(self.robots)
        if not robots or not all(isinstance(r, RobotSpec) for r in robots):
            raise ScenarioError(f"robots must be a non-empty sequence of RobotSpec, got {self.robots!r}")
        humans = tuple(self.humans)
        if not all(isinstance(h, HumanSpec) for h in humans):
            raise ScenarioError(f"humans must be a sequence of HumanSpec, got {self.humans!r}")
        polygons = []
        for i, poly in enumerate(self.polygons):
            vs = tuple(_point(f"polygon {i} vertex", v) for v in poly)
            if len(vs) < 3:
                raise ScenarioError(f"polygon {i} needs at least 3 vertices, got {len(vs)}")
            area2 = sum(
                vs[k][0] * vs[(k + 1) % len(vs)][1] - vs[(k + 1) % len(vs)][0] * vs[k][1] for k in range(len(vs))
            )
            if area2 < 0:
                vs = vs[::-1]
            turns = [_cross(vs[k], vs[(k + 1) % len(vs)], vs[(k + 2) % len(vs)]) for k in range(len(vs))]
            if abs(area2) < 1e-12 or min(turns) <= 0.0:
                raise ScenarioError(f"polygon {i} must be convex with non-collinear vertices, got {poly!r}")
            polygons.append(vs)
        segments = []
        for i, seg in enumerate(self.segments):
            try:
                a, b = seg
            except (TypeError, ValueError) as exc:
                raise ScenarioError(f"segment {i} must be two points ((x1, y1), (x2, y2)), got {seg!r}") from exc
            a, b = _point(f"segment {i} end", a), _point(f"segment {i} end", b)
            if a == b:
                raise ScenarioError(f"segment {i} must have non-zero length, got {seg!r}")
            segments.append((a, b))
        object.__setattr__(self, "robots", robots)
        object.__setattr__(self, "humans", humans)
        object.__setattr__(self, "polygons", tuple(polygons))
        object.__setattr__(self, "segments", tuple(segments))

    # ------------------------------------------------------------------ derived
    @property
    def has_obstacles(self) -> bool:
        return bool(self.polygons or self.segments)

    def obstacle_segments(self) -> np.ndarray:
        """(M, 4) float64 rows x1, y1, x2, y2 (m): every polygon edge, then every segment."""
        rows = [(*a, *b) for poly in self.polygons for a, b in polygon_edges(poly)]
        rows += [(*a, *b) for a, b in self.segments]
        return np.array(rows, dtype=np.float64).reshape(-1, 4)

    def points(self) -> np.ndarray:
        """(P, 2) every start, goal and vertex, for range checks."""
        pts = [p for r in self.robots for p in (r.start, r.goal)] + [p for h in self.humans for p in (h.start, h.goal)]
        pts += [v for poly in self.polygons for v in poly] + [p for seg in self.segments for p in seg]
        return np.array(pts, dtype=np.float64).reshape(-1, 2)

    # ------------------------------------------------------------------ JSON
    def to_dict(self) -> dict[str, Any]:
        return {
            "robots": [{"start": list(r.start), "goal": list(r.goal), "theta": r.theta} for r in self.robots],
            "humans": [{"start": list(h.start), "goal": list(h.goal), "radius": h.radius, "v_pref": h.v_pref}
                       for h in self.humans],
            "polygons": [[list(v) for v in poly] for poly in self.polygons],
            "segments": [[list(a), list(b)] for a, b in self.segments],
        }

    def to_json(self) -> str:
        """JSON text; floats keep every bit (Python writes the shortest repr that round-trips)."""
        return json.dumps(self.to_dict())

    @classmethod
    def from_dict(cls, data: Any) -> Scenario:
        if not isinstance(data, dict):
            raise ScenarioError(f"a scenario must be a JSON object, got {type(data).__name__}")
        valid = {"robots", "humans", "polygons", "segments"}
        unknown = sorted(set(data) - valid)
        if unknown:
            raise ScenarioError(f"unknown scenario key(s) {unknown}; valid keys are {sorted(valid)}")
        try:
            robots = tuple(RobotSpec(tuple(r["start"]), tuple(r["goal"]), r["theta"]) for r in data["robots"])
            humans = tuple(
                HumanSpec(tuple(h["start"]), tuple(h["goal"]), h["radius"], h["v_pref"]) for h in data.get("humans", [])
            )
        except (KeyError, TypeError) as exc:
            raise ScenarioError(f"malformed scenario robots/humans ({exc!r}): each robot needs start, goal, theta; "
                                f"each human start, goal, radius, v_pref") from exc
        polygons = tuple(tuple(tuple(v) for v in poly) for poly in data.get("polygons", []))
        segments = tuple(tuple(tuple(p) for p in seg) for seg in data.get("segments", []))
        return cls(robots, humans, polygons, segments)

    @classmethod
    def from_json(cls, text: str) -> Scenario:
        return cls.from_dict(json.loads(text))
