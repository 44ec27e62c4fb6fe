"""Scenario generators: objects whose ``generate(rng, config)`` draws a :class:`Scenario`.

A config names its generator (``scenario="circle_crossing"``, see :data:`GENERATORS`) or holds a
generator object. Every generator draws its static obstacles first (if any), then places robot 0
at its fixed start and goal, the other robots and the humans by rejection sampling
(:mod:`crowdnav_env.scenarios`): starts and goals keep the pairwise clearance and stay
``radius + discomfort_dist`` away from every obstacle. Circle and square crossing draw exactly
what they always drew, so their episodes are unchanged for every seed. See docs/worlds.md.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .config import ConfigError, CrowdNavConfig
from .scenario import HumanSpec, RobotSpec, Scenario, polygon_edges
from .scenarios import (
    SpawnRules,
    UniformCandidates,
    check_density,
    circle_candidates,
    spawn,
    spawn_counted,
    square_candidates,
)
from .state import AgentArrays

__all__ = [
    "GENERATORS",
    "CircleCrossing",
    "Corridor",
    "Doorway",
    "ObstacleField",
    "ScenarioGenerator",
    "SquareCrossing",
    "resolve_generator",
    "scenario_from_arrays",
]


def scenario_from_arrays(robots: AgentArrays, humans: AgentArrays, polygons=(), segments=()) -> Scenario:
    """The :class:`Scenario` of spawned arrays (exact: float64 values become Python floats)."""
    return Scenario(
        robots=tuple(RobotSpec(tuple(p), tuple(g), t) for p, g, t in
                     zip(robots.position.tolist(), robots.goal.tolist(), robots.theta.tolist())),
        humans=tuple(HumanSpec(tuple(p), tuple(g), r, v) for p, g, r, v in zip(
            humans.position.tolist(), humans.goal.tolist(), humans.radius.tolist(), humans.v_pref.tolist()
        )),
        polygons=tuple(polygons),
        segments=tuple(segments),
    )


class ScenarioGenerator:
    """Base class. Subclasses set ``name`` and override :meth:`spawn_rules`, and for worlds with
    obstacles :meth:`obstacles` and :meth:`obstacle_slots`."""

    name: ClassVar[str] = ""

    def obstacles(self, rng: np.random.Generator, config: CrowdNavConfig) -> tuple[tuple, tuple]:
        """(polygons, segments) of a new episode; none by default (no draws)."""
        return (), ()

    def obstacle_slots(self, config: CrowdNavConfig) -> int:
        """Rows of the observation's ``obstacles`` array (the most edges a scenario has); 0: no key."""
        return 0

    def spawn_rules(self, config: CrowdNavConfig, polygons=(), segments=()) -> SpawnRules:
        raise NotImplementedError

    def extent(self, config: CrowdNavConfig, v_max: float) -> float:
        """Half-width in m of the axis-aligned square around the origin that holds every spawned
        start, goal and obstacle vertex (v_max: the fastest agent's v_pref, for spawn noise)."""
        return config.circle_radius + v_max

    def check_density(self, config: CrowdNavConfig) -> None:
        """Raise ConfigError when ``config``'s crowd cannot be placed on every reset (see
        :func:`crowdnav_env.scenarios.check_density`); results are cached per (generator, config)."""
        _check_density_cached(self, config)

    def restarts(self, rng: np.random.Generator, config: CrowdNavConfig, max_restarts: int) -> int:
        """Scene restarts that placing one scene from ``rng`` needs (ConfigError past max_restarts)."""
        polygons, segments = self.obstacles(rng, config)
        return spawn_counted(config, rng, self.spawn_rules(config, polygons, segments), max_restarts)[2]

    def generate(self, rng: np.random.Generator, config: CrowdNavConfig) -> Scenario:
        """A new scenario drawn from ``rng`` (obstacles, then robots, then humans)."""
        return scenario_from_arrays(*self.generate_arrays(rng, config))

    def generate_arrays(
        self, rng: np.random.Generator, config: CrowdNavConfig
    ) -> tuple[AgentArrays, AgentArrays, tuple, tuple]:
        """What :meth:`generate` draws, before it becomes a :class:`Scenario`: (robots, humans,
        polygons, segments), the spawned states (zero velocities) and the static obstacles."""
        polygons, segments = self.obstacles(rng, config)
        robots, humans = spawn(config, rng, self.spawn_rules(config, polygons, segments))
        return robots, humans, polygons, segments


@functools.lru_cache(maxsize=512)
def _check_density_cached(generator: ScenarioGenerator, config: CrowdNavConfig) -> None:
    check_density(config, lambda rng, budget: generator.restarts(rng, config, budget))


def _obstacle_rules(rules: SpawnRules, polygons, segments) -> SpawnRules:
    if not polygons and not segments:
        return rules
    edges = [(*a, *b) for poly in polygons for a, b in polygon_edges(poly)] + [(*a, *b) for a, b in segments]
    return SpawnRules(rules.draw, rules.pairwise_all, rules.robot_start, rules.robot_goal, rules.size_setting,
                      np.array(edges, dtype=np.float64).reshape(-1, 4),
                      tuple(np.array(p, dtype=np.float64) for p in polygons), rules.mirrored)


@dataclass(frozen=True)
class CircleCrossing(ScenarioGenerator):
    """The paper's circle crossing (radius ``circle_radius``); see :mod:`crowdnav_env.scenarios`."""

    name: ClassVar[str] = "circle_crossing"

    def spawn_rules(self, config, polygons=(), segments=()):
        r = config.circle_radius
        rules = SpawnRules(circle_candidates, True, (0.0, -r), (0.0, r), "circle_radius", mirrored=True)
        return _obstacle_rules(rules, polygons, segments)


@dataclass(frozen=True)
class SquareCrossing(ScenarioGenerator):
    """Square crossing over a ``square_width`` square; see :mod:`crowdnav_env.scenarios`."""

    name: ClassVar[str] = "square_crossing"

    def spawn_rules(self, config, polygons=(), segments=()):
        r = config.circle_radius
        rules = SpawnRules(square_candidates, False, (0.0, -r), (0.0, r), "square_width")
        return _obstacle_rules(rules, polygons, segments)

    def extent(self, config, v_max):
        return max(config.square_width, config.circle_radius)


@dataclass(frozen=True)
class Corridor(ScenarioGenerator):
    """Two parallel walls ``width`` m apart and ``length`` m long along y, centred on the origin.

    The robot walks end to end along the axis, from (0, -(length/2 - 1)) to (0, length/2 - 1)
    (register with ``circle_radius = length/2 - 1`` so the metrics' minimum time is right). Each
    human walks one way or the other with probability 1/2: start y within 0.5..length/2 - 0.5 m of
    the centre on one half, goal within 3..length/2 - 0.5 m on the other, x uniform across the
    corridor at least ``radius + discomfort_dist`` from the walls. Starts keep the clearance from
    starts and goals from goals (square crossing's rule: the goal areas at the two ends overlap
    the other direction's starts).
    """

    name: ClassVar[str] = "corridor"
    length: float = 12.0
    width: float = 3.0

    def __post_init__(self) -> None:
        if not (self.width > 1.0 and self.length > 8.0):
            raise ConfigError(
                f"corridor needs width > 1 m and length > 8 m, got width={self.width}, length={self.length}"
            )

    def _walls(self):
        h, w = self.length / 2.0, self.width / 2.0
        return (((-w, -h), (-w, h)), ((w, -h), (w, h)))

    def obstacles(self, rng, config):
        return (), self._walls()

    def obstacle_slots(self, config):
        return 2

    def extent(self, config, v_max):
        return self.length / 2.0 + 0.5

    def spawn_rules(self, config, polygons=(), segments=()):
        h, w = self.length / 2.0, self.width / 2.0
        end = h - 1.0

        def from_uniforms(cfg, u, v_pref):
            sign = np.where(u[:, 0] > 0.5, 1.0, -1.0)
            x_half = w - 0.5  # centres at least 0.5 m from the walls; the spawn check enforces r + 0.2
            start = np.stack([(u[:, 1] * 2.0 - 1.0) * x_half, -sign * (0.5 + u[:, 2] * (h - 1.0))], axis=1)
            goal = np.stack([(u[:, 3] * 2.0 - 1.0) * x_half, sign * (3.0 + u[:, 4] * (h - 3.5))], axis=1)
            return start, goal

        draw = UniformCandidates(from_uniforms, 5)
        size = f"Corridor(length={self.length}, width={self.width})"
        return _obstacle_rules(SpawnRules(draw, False, (0.0, -end), (0.0, end), size), polygons, segments)


@dataclass(frozen=True)
class Doorway(ScenarioGenerator):
    """A wall along y = 0 from x = -half_length to half_length with a ``gap`` m opening at x = 0,
    across the robot's path from (0, -circle_radius) to (0, circle_radius).

    Humans cross both ways through the opening: each draws a crossing point (c, 0) with
    |c| < 0.2 m, a distance rho in [1.5, circle_radius + 0.5] m and a direction whose angle to
    the wall is at least 37 degrees (|sin| >= 0.6); it starts at (c, 0) + rho * direction and
    its goal is the start reflected through the crossing point, so its straight path goes
    through the door.
    """

    name: ClassVar[str] = "doorway"
    gap: float = 1.2
    half_length: float = 6.0

    def __post_init__(self) -> None:
        if not (0.0 < self.gap < 2.0 * self.half_length):
            raise ConfigError(f"doorway gap must be in (0, 2 * half_length), got gap={self.gap}")

    def obstacles(self, rng, config):
        g, h = self.gap / 2.0, self.half_length
        return (), (((-h, 0.0), (-g, 0.0)), ((g, 0.0), (h, 0.0)))

    def obstacle_slots(self, config):
        return 2

    def extent(self, config, v_max):
        return max(self.half_length, config.circle_radius + 0.5) + 0.5

    def spawn_rules(self, config, polygons=(), segments=()):
        r = config.circle_radius

        def from_uniforms(cfg, u, v_pref):
            n = u.shape[0]
            c = (u[:, 0] * 2.0 - 1.0) * 0.2
            rho = 1.5 + u[:, 1] * (r - 1.0)
            s = (0.6 + u[:, 2] * 0.4) * np.where(u[:, 3] > 0.5, 1.0, -1.0)  # sin of the direction
            cos = np.sqrt(1.0 - s * s) * np.where(u[:, 4] > 0.5, 1.0, -1.0)
            d = np.stack([cos, s], axis=1) * rho[:, None]
            centre = np.stack([c, np.zeros(n)], axis=1)
            return centre + d, centre - d

        draw = UniformCandidates(from_uniforms, 5)
        return _obstacle_rules(SpawnRules(draw, True, (0.0, -r), (0.0, r), "circle_radius"), polygons, segments)


@dataclass(frozen=True)
class ObstacleField(ScenarioGenerator):
    """Circle crossing of radius ``circle_radius`` among 3..6 random convex obstacles.

    Each obstacle is a regular polygon of 3..6 vertices with a random rotation and a diameter
    (twice its circumradius) uniform in [min_size, max_size] m, centred uniformly in the disc of
    radius ``circle_radius - 1.5`` m; obstacles keep at least ``min_gap`` m between their
    circumscribed circles so that a human can pass between any two. Humans spawn as in circle
    crossing, clear of the obstacles.
    """

    name: ClassVar[str] = "obstacle_field"
    min_obstacles: int = 3
    max_obstacles: int = 6
    min_size: float = 0.3
    max_size: float = 1.0
    min_gap: float = 0.8
    max_vertices: int = 6

    def __post_init__(self) -> None:
        if not (1 <= self.min_obstacles <= self.max_obstacles and 0 < self.min_size <= self.max_size
                and 3 <= self.max_vertices):
            raise ConfigError(f"obstacle_field settings are inconsistent: {self!r}")

    def obstacle_slots(self, config):
        return self.max_obstacles * self.max_vertices

    def obstacles(self, rng, config):
        inner = config.circle_radius - 1.5
        if inner <= self.max_size:
            raise ConfigError(
                f"obstacle_field needs circle_radius > {1.5 + self.max_size} m, got {config.circle_radius}"
            )
        count = int(rng.integers(self.min_obstacles, self.max_obstacles + 1))
        placed: list[tuple[float, float, float]] = []  # centre x, y, circumradius
        polygons = []
        for _ in range(10_000):
            if len(placed) == count:
                break
            u = rng.random(5)
            rad = 0.5 * (self.min_size + u[0] * (self.max_size - self.min_size))
            rho, phi = inner * math.sqrt(u[1]), 2.0 * math.pi * u[2]
            cx, cy = rho * math.cos(phi), rho * math.sin(phi)
            if any(math.hypot(cx - x, cy - y) < rad + r + self.min_gap for x, y, r in placed):
                continue
            k = 3 + int(u[3] * (self.max_vertices - 2))
            rot = 2.0 * math.pi * u[4]
            polygons.append(tuple(
                (cx + rad * math.cos(rot + 2 * math.pi * j / k), cy + rad * math.sin(rot + 2 * math.pi * j / k))
                for j in range(k)
            ))
            placed.append((cx, cy, rad))
        else:
            raise ConfigError(
                f"could not place {count} obstacles in obstacle_field (circle_radius={config.circle_radius})"
            )
        return tuple(polygons), ()

    def spawn_rules(self, config, polygons=(), segments=()):
        r = config.circle_radius
        rules = SpawnRules(circle_candidates, True, (0.0, -r), (0.0, r), "circle_radius", mirrored=True)
        return _obstacle_rules(rules, polygons, segments)


#: The generators a config can name, by name.
GENERATORS: dict[str, ScenarioGenerator] = {
    g.name: g for g in (CircleCrossing(), SquareCrossing(), Corridor(), Doorway(), ObstacleField())
}


def resolve_generator(config: CrowdNavConfig) -> ScenarioGenerator:
    """The generator object of ``config.scenario`` (a name of :data:`GENERATORS` or an object)."""
    if isinstance(config.scenario, str):
        return GENERATORS[config.scenario]
    return config.scenario

