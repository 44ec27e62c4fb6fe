"""Scenario generators: the starts and goals of robots and humans, drawn from one RNG.

Circle crossing (docs/env.md, "Scenario generation"): robot 0 starts at (0, -R) with goal (0, R), heading +y.
Every other agent (extra robots of the multi-robot env first, then humans) gets an angle
a ~ U[0, 2pi) and starts at R (cos a, sin a) plus noise U[-0.5, 0.5] * v_pref on x and on y; its goal
is the start reflected through the origin. A candidate is rejected when its start or its goal is
closer than r + r_other + discomfort_dist to any placed agent's start or goal.

Square crossing: robot 0 as above. Other agents start at (U * W/2 * sign, (U - 0.5) * W) with a
random sign and aim at a goal drawn the same way on the opposite half; starts keep the clearance
from other starts and goals from other goals.

Rejection sampling is bounded: ``config.spawn_max_attempts`` candidates per agent, drawn in rounds
of 16, 32, ... (:mod:`crowdnav_env.placement`); past that the scene is drawn again, and past the
restart limits a :class:`~crowdnav_env.config.ConfigError` says which setting to change. Draws made
of ``rng.random`` rows (:class:`UniformCandidates`: every built-in world) with fixed human
attributes draw the doubles of many rounds at once (:class:`~crowdnav_env.uniform_stream.UniformStream`)
and leave the Generator exactly where drawing the rounds one at a time leaves it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .config import ConfigError, CrowdNavConfig
from .placement import FIRST_BATCH, PlacedPoints, RoundsFn, StreamRounds, first_fit, rng_rounds
from .state import AgentArrays
from .uniform_stream import UniformStream

__all__ = [
    "SpawnRules", "UniformCandidates", "check_capacity", "check_density", "circle_candidates", "crossing_rules",
    "respawn_human", "spawn", "spawn_counted", "square_candidates",
]

#: draw(config, rng, v_pref, n) -> n candidate (start, goal) pairs, each (n, 2) in m
DrawFn = Callable[[CrowdNavConfig, np.random.Generator, float, int], tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class SpawnRules:
    """How a world places its agents by rejection sampling.

    draw: candidate (start, goal) pairs for one agent. pairwise_all: True to test a candidate's
    start and goal against every placed start and goal (circle crossing's rule); False to test
    starts against starts and goals against goals (square crossing's). robot_start, robot_goal:
    robot 0's fixed start and goal (m). edges (M, 4) and polygons (CCW vertex arrays): static
    obstacles that every start and goal keeps ``radius + discomfort_dist`` away from.
    size_setting: what a placement error tells the user to enlarge: a config setting's name
    (``"circle_radius"``, named with its value) or the generator's own size (e.g.
    ``"Corridor(length=12.0, width=3.0)"``). mirrored: every drawn goal is
    its start reflected through the origin (goal = -start, exactly) and so are robot 0's, so the
    placed starts and goals form a set symmetric about the origin; with ``pairwise_all`` a
    candidate's goal is then exactly as far from that set as its start (|-s - p| = |s - (-p)|, the
    same floating-point operations), and only its start is tested against it.
    """

    draw: DrawFn
    pairwise_all: bool
    robot_start: tuple[float, float]
    robot_goal: tuple[float, float]
    size_setting: str
    edges: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    polygons: tuple[np.ndarray, ...] = ()
    mirrored: bool = False


def crossing_rules(config: CrowdNavConfig) -> SpawnRules:
    """The circle- or square-crossing rules of ``config.scenario`` (no obstacles)."""
    r = config.circle_radius
    circle = config.scenario == "circle_crossing"
    return SpawnRules(
        circle_candidates if circle else square_candidates, circle, (0.0, -r), (0.0, r),
        "circle_radius" if circle else "square_width", mirrored=circle,
    )

#: from_uniforms(config, u, v_pref) -> the (start, goal) pairs, each (n, 2) in m, of the n candidates
#: that the rows of ``u`` (n, width), uniform doubles in [0, 1), make
UniformsFn = Callable[[CrowdNavConfig, np.ndarray, float], tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class UniformCandidates:
    """A :data:`DrawFn` whose n candidates are ``from_uniforms(config, rng.random((n, width)), v_pref)``:
    row by row, so candidate i is made of doubles i * width .. (i + 1) * width - 1 of the draw.
    Placement then draws the candidates of many rounds in one block (:func:`spawn`)."""

    from_uniforms: UniformsFn
    width: int

    def __call__(
        self, config: CrowdNavConfig, rng: np.random.Generator, v_pref: float, n: int
    ) -> tuple[np.ndarray, np.ndarray]:
        return self.from_uniforms(config, rng.random((n, self.width)), v_pref)


def _circle_from_uniforms(config: CrowdNavConfig, u: np.ndarray, v_pref: float) -> tuple[np.ndarray, np.ndarray]:
    """Circle crossing: the (start, goal) pairs, each (n, 2), on the circle of radius ``circle_radius``
    that the rows of ``u`` (n, 3) make: angle, x noise, y noise."""
    n = u.shape[0]
    angle = u[:, 0] * (2.0 * math.pi)
    # start = R (cos a, sin a) + (u1 - 0.5, u2 - 0.5) * v_pref, in as few NumPy calls as it takes
    start = np.empty((n, 2))
    np.cos(angle, out=start[:, 0])
    np.sin(angle, out=start[:, 1])
    start *= config.circle_radius
    noise = u[:, 1:3] - 0.5
    noise *= v_pref
    start += noise
    return start, -start


def _square_from_uniforms(config: CrowdNavConfig, u: np.ndarray, v_pref: float) -> tuple[np.ndarray, np.ndarray]:
    """Square crossing: the (start, goal) pairs, each (n, 2), across the ``square_width`` square
    that the rows of ``u`` (n, 5) make: side, start x, start y, goal x, goal y."""
    sign = np.where(u[:, 0] > 0.5, 1.0, -1.0)
    w = config.square_width
    start = np.stack([u[:, 1] * w * 0.5 * sign, (u[:, 2] - 0.5) * w], axis=1)
    goal = np.stack([u[:, 3] * w * 0.5 * -sign, (u[:, 4] - 0.5) * w], axis=1)
    return start, goal


#: circle_candidates(config, rng, v_pref, n): n circle-crossing (start, goal) pairs, each (n, 2)
circle_candidates = UniformCandidates(_circle_from_uniforms, 3)
#: square_candidates(config, rng, v_pref, n): n square-crossing (start, goal) pairs, each (n, 2)
square_candidates = UniformCandidates(_square_from_uniforms, 5)


def _place(
    config: CrowdNavConfig, rounds: RoundsFn, radius: float, v_pref: float, placed: PlacedPoints, index: int,
    rules: SpawnRules,
) -> tuple[list[float], list[float]]:
    """Start and goal ([x, y] each, m) of agent ``index`` (robots first, then humans) that keep clearance
    from ``placed`` and the obstacles (:func:`~crowdnav_env.placement.first_fit`), or a
    :class:`_PlacementError` naming the agent."""
    fit = first_fit(rounds, radius, v_pref, placed, config.spawn_max_attempts, rules.edges, rules.polygons)
    if fit is not None:
        return fit
    k = config.robot_num
    what = f"robot {index}" if index < k else f"human {index - k}"
    size = rules.size_setting
    if hasattr(config, size):  # a config setting: name its value
        counts, enlarge = f"{size}={getattr(config, size)}", f"raise {size}"
    else:  # the scenario generator's own size (e.g. a corridor's length and width)
        counts, enlarge = size, f"enlarge {size}"
    raise _PlacementError(
        f"could not place {what} in the {config.scenario} scenario after {config.spawn_max_attempts} "
        f"attempts (human_num={config.human_num}, robot_num={config.robot_num}, {counts}): "
        f"lower human_num or robot_num, {enlarge}, or raise spawn_max_attempts",
        index,
    )


def _human_attributes(config: CrowdNavConfig, rng: np.random.Generator) -> tuple[float, float]:
    """(radius m, v_pref m/s) of a new human."""
    if config.randomize_attributes:
        v_pref, radius = rng.uniform(0.5, 1.5), rng.uniform(0.3, 0.5)
        return float(radius), float(v_pref)
    return config.human_radius, config.human_v_pref


class _PlacementError(ConfigError):
    """An agent found no free spot; ``index`` is its place in the placement order."""

    def __init__(self, message: str, index: int = 0) -> None:
        super().__init__(message)
        self.index = index


_SCENE_RESTARTS = 200  # sequential placement can paint itself into a corner: start over this often,
_RESTART_BUDGET = 20_000  # ... while the restarts re-place at most this many agents in all
_PROBE_SEEDS = 8  # check_density places the crowd from this many fixed seeds ...
_PROBE_RESTARTS = 24  # ... and refuses it when they need more restarts than this in all


def check_capacity(config: CrowdNavConfig) -> None:
    """Reject, without drawing anything, a crowd that cannot fit whatever the draws.

    Spawned points (circle crossing: every start and goal; square crossing: the starts, and the
    goals, separately) keep a clearance c >= 2 * r_min + discomfort_dist from each other, so
    discs of radius c / 2 around them are disjoint and lie in the spawn region grown by c / 2:
    their total area cannot exceed that region's area, and in the (convex) square not
    pi / sqrt(12) of it, the densest packing of equal discs (Fejes Toth).
    """
    k, n = config.robot_num, config.human_num
    if n + k <= 1:
        return
    r_min = min(config.robot_radius, 0.3 if config.randomize_attributes else config.human_radius)
    if n == 0:
        r_min = config.robot_radius
    c = 2.0 * r_min + config.human_separation
    disc = math.pi * (c / 2.0) ** 2
    if config.scenario == "circle_crossing":
        v_max = max(config.robot_v_pref, 1.5 if config.randomize_attributes else config.human_v_pref)
        a = 0.5 * math.sqrt(2.0) * v_max + c / 2.0
        inner = max(0.0, config.circle_radius - a)
        area = math.pi * ((config.circle_radius + a) ** 2 - inner**2)
        points, size = 2 * (n + k), "circle_radius"
    else:
        area = (config.square_width + c) ** 2 * (math.pi / math.sqrt(12.0))
        points, size = n + k - 1, "square_width"  # robot 0's start is fixed, outside the draw
    if points * disc > area:
        raise ConfigError(
            f"{n} humans and {k} robot(s) cannot fit in the {config.scenario} scenario "
            f"({size}={getattr(config, size)}): {points} spawn points {c:.2f} m apart need at least "
            f"{points * disc:.0f} m^2, the spawn area holds {area:.0f} m^2; lower human_num or robot_num, "
            f"human_radius, robot_radius or discomfort_dist, or raise {size}"
        )


def spawn(
    config: CrowdNavConfig, rng: np.random.Generator, rules: SpawnRules | None = None
) -> tuple[AgentArrays, AgentArrays]:
    """Starts, goals and attributes of all robots and humans for a new episode.

    Returns (robots, humans) with zero velocities. Robot 0 always has the world's fixed start and
    goal (circle and square crossing: (0, -R) and (0, R)), so a one-robot episode does not depend
    on ``robot_num``'s code path. ``rules`` default to ``config.scenario``'s crossing rules. A
    crowd that cannot fit at all is rejected up front (:func:`check_capacity`). When an agent
    cannot be placed after ``spawn_max_attempts`` candidates, the whole scene is drawn again
    (sequential placement can paint itself into a corner), at most 200 times and at most 20000
    agents re-placed in all; past that :class:`ConfigError`. A seed whose first draw places
    everyone draws exactly what it always did. Configs whose crowd needs restarts often are
    refused when the simulator is built (:func:`check_density`), so this limit is not reached.
    """
    return spawn_counted(config, rng, rules)[:2]


def spawn_counted(
    config: CrowdNavConfig, rng: np.random.Generator, rules: SpawnRules | None = None, max_restarts: int | None = None
) -> tuple[AgentArrays, AgentArrays, int]:
    """:func:`spawn`, also returning how many times the scene was drawn again."""
    rules = crossing_rules(config) if rules is None else rules
    if rules.edges.shape[0] == 0:
        check_capacity(config)
    total = config.robot_num + config.human_num
    tries = max(1, min(_SCENE_RESTARTS, _RESTART_BUDGET // max(total, 1)))
    if max_restarts is not None:
        tries = min(tries, max_restarts + 1)
    stream = None
    if isinstance(rules.draw, UniformCandidates) and not config.randomize_attributes:
        # nothing else is drawn between the rounds: make the candidates of many rounds at once
        stream = UniformStream(rng)
        rounds = StreamRounds(config, rules.draw, stream, FIRST_BATCH * max(total - 1, 1))
    else:
        rounds = rng_rounds(config, rng, rules.draw)
    try:
        for restart in range(tries):
            try:
                return (*_spawn_once(config, rng, rounds, rules), restart)
            except _PlacementError as error:
                last = error
    finally:
        if stream is not None:
            stream.close()  # rng as drawing the rounds one at a time leaves it
    raise ConfigError(f"{last} (the whole scene was drawn {tries} times: the crowd is too dense to place)")


def _spawn_once(
    config: CrowdNavConfig, rng: np.random.Generator, rounds: RoundsFn, rules: SpawnRules
) -> tuple[AgentArrays, AgentArrays]:
    """One try at placing the scene: candidates from ``rounds``, human attributes from ``rng``."""
    k, n = config.robot_num, config.human_num
    placed = PlacedPoints(rules.pairwise_all, rules.mirrored, config.human_separation)
    placed.add(rules.robot_start, rules.robot_goal, config.robot_radius)
    starts, goals = [list(rules.robot_start)], [list(rules.robot_goal)]
    radii, v_prefs = [config.robot_radius] * k, [config.robot_v_pref] * k
    for i in range(1, k):
        start, goal = _place(config, rounds, config.robot_radius, config.robot_v_pref, placed, i, rules)
        placed.add(start, goal, config.robot_radius)
        starts.append(start)
        goals.append(goal)
    randomized = config.randomize_attributes
    radius, v_pref = config.human_radius, config.human_v_pref
    for i in range(k, k + n):
        if randomized:
            radius, v_pref = _human_attributes(config, rng)
        radii.append(radius)
        v_prefs.append(v_pref)
        start, goal = _place(config, rounds, radius, v_pref, placed, i, rules)
        placed.add(start, goal, radius)
        starts.append(start)
        goals.append(goal)
    robots, humans = AgentArrays.empty(k), AgentArrays.empty(n)
    position, goal_array = np.array(starts, dtype=np.float64), np.array(goals, dtype=np.float64)
    radius_array, v_pref_array = np.array(radii, dtype=np.float64), np.array(v_prefs, dtype=np.float64)
    for agents, rows in ((robots, slice(0, k)), (humans, slice(k, k + n))):
        agents.position[:], agents.goal[:] = position[rows], goal_array[rows]
        agents.radius[:], agents.v_pref[:] = radius_array[rows], v_pref_array[rows]
        # Robots face their goal (robot 0: +y, theta = pi/2); humans too.
        d = agents.goal - agents.position
        agents.theta[:] = np.arctan2(d[:, 1], d[:, 0])
    return robots, humans


def respawn_human(
    config: CrowdNavConfig, rng: np.random.Generator, index: int, humans: AgentArrays, robots: AgentArrays,
    rules: SpawnRules | None = None,
) -> bool:
    """Give human ``index`` a new start and goal (nonstop humans), in place; True if it moved.

    The new start keeps the spawn clearance from every other agent's current position and
    goal; its velocity is reset to zero. When no free spot is found within
    ``spawn_max_attempts`` candidates the human stays at its goal (False) and the simulator
    tries again on the next step.
    """
    rules = crossing_rules(config) if rules is None else rules
    placed = PlacedPoints(rules.pairwise_all, False, config.human_separation)  # positions are not mirrored
    for agents, skip in ((robots, -1), (humans, index)):
        for j, (p, g, r) in enumerate(zip(agents.position.tolist(), agents.goal.tolist(), agents.radius.tolist())):
            if j != skip:
                placed.add(p, g, r)
    fit = first_fit(
        rng_rounds(config, rng, rules.draw), float(humans.radius[index]), float(humans.v_pref[index]), placed,
        config.spawn_max_attempts, rules.edges, rules.polygons,
    )
    if fit is None:
        return False
    start, new_goal = fit
    humans.position[index], humans.goal[index] = start, new_goal
    humans.velocity[index] = 0.0
    humans.theta[index] = math.atan2(new_goal[1] - start[1], new_goal[0] - start[0])
    return True


def _crossing_fill(config: CrowdNavConfig) -> float:
    """Fraction of the crossing's spawn area (as in :func:`check_capacity`) that discs of half the
    largest clearance around every spawn point cover: small means placement cannot jam."""
    k, n = config.robot_num, config.human_num
    r_max = max(config.robot_radius, 0.5 if config.randomize_attributes else config.human_radius)
    c = 2.0 * r_max + config.human_separation
    disc = math.pi * (c / 2.0) ** 2
    if config.scenario == "circle_crossing":
        v_max = max(config.robot_v_pref, 1.5 if config.randomize_attributes else config.human_v_pref)
        a = 0.5 * math.sqrt(2.0) * v_max + c / 2.0
        inner = max(0.0, config.circle_radius - a)
        return 2 * (n + k) * disc / (math.pi * ((config.circle_radius + a) ** 2 - inner**2))
    return (n + k) * disc / (config.square_width + c) ** 2


_SPARSE_FILL = 0.15  # crossing crowds this sparse never needed a restart: no trial placement


def check_density(config: CrowdNavConfig, generate_counted) -> None:
    """Refuse, when the simulator is built, a crowd that the spawner cannot place reliably.

    ``generate_counted(rng)`` draws one scene and returns the number of restarts it needed (or
    raises ConfigError). The crowd is placed from ``_PROBE_SEEDS`` fixed seeds (a private RNG,
    not the episode's); more than ``_PROBE_RESTARTS`` restarts in all (a mean of 3 per reset)
    refuses the config. An accepted config needs few restarts per reset, so the 200 that a reset
    may use fail with a probability far below 1e-20. Measured on circle crossing, radius 4 m,
    default radii: 20 humans need 0.65 restarts per reset on average, 21 need 2.1, 22 need 6.4
    (refused), 24 need > 100; with ``randomize_attributes`` even 18 humans rarely place. Crossing
    crowds sparse enough that placement cannot jam (:func:`_crossing_fill` at most 0.15, with the
    default ``spawn_max_attempts``) skip the trial.
    """
    if config.scenario in ("circle_crossing", "square_crossing") and config.spawn_max_attempts >= 1000:
        check_capacity(config)
        if _crossing_fill(config) <= _SPARSE_FILL:
            return
    used = 0
    for seed in range(_PROBE_SEEDS):
        try:
            used += generate_counted(np.random.default_rng(seed), _PROBE_RESTARTS - used)
        except ConfigError as error:
            raise ConfigError(
                f"human_num={config.human_num} with robot_num={config.robot_num} is too dense for the "
                f"{getattr(config.scenario, 'name', config.scenario)} scenario to place on every reset: placing it "
                "from "
                f"{_PROBE_SEEDS} trial seeds needed more than {_PROBE_RESTARTS} scene restarts (the bound: at most "
                f"{_PROBE_RESTARTS} in {_PROBE_SEEDS} trials); lower human_num, robot_num, human_radius, robot_radius "
                f"or discomfort_dist, or enlarge the scenario "
                f"({error})"
            ) from None
