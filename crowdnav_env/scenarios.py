"""Scenario generators: the starts and goals of robots and humans, drawn from one RNG.

Circle crossing (docs/env.md, "Scenario generation"): robot 0 starts at (0, -R) with goal (0, R), heading +y.
Every other agent (extra robots of the multi-robot env first, then humans) gets an angle
a ~ U[0, 2pi) and starts at R (cos a, sin a) plus noise U[-0.5, 0.5] * v_pref on x and on y; its goal
is the start reflected through the origin. A candidate is rejected when its start or its goal is
closer than r + r_other + discomfort_dist to any placed agent's start or goal.

Square crossing: robot 0 as above. Other agents start at (U * W/2 * sign, (U - 0.5) * W) with a
random sign and aim at a goal drawn the same way on the opposite half; starts keep the clearance
from other starts and goals from other goals.

Rejection sampling is bounded: ``config.spawn_max_attempts`` candidates per agent, drawn in small
vectorised batches; past that a :class:`~crowdnav_env.config.ConfigError` says which setting
to change.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .config import ConfigError, CrowdNavConfig
from .obstacle_geometry import points_clearance
from .state import AgentArrays

__all__ = [
    "SpawnRules", "check_capacity", "check_density", "circle_candidates", "crossing_rules", "respawn_human", "spawn",
    "spawn_counted", "square_candidates",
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
    size_setting: the config setting to name in a placement error. mirrored: every drawn goal is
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
        _draw_candidates, circle, (0.0, -r), (0.0, r), "circle_radius" if circle else "square_width", mirrored=circle
    )

_FIRST_BATCH = 16  # candidates drawn in the first vectorised rejection-sampling round
_MAX_BATCH = 4096  # each failed round doubles the batch, up to this


def _draw_candidates(
    config: CrowdNavConfig, rng: np.random.Generator, v_pref: float, n: int
) -> tuple[np.ndarray, np.ndarray]:
    """n candidate (start, goal) pairs for one agent of ``config.scenario``'s crossing, each (n, 2)."""
    if config.scenario == "circle_crossing":
        return circle_candidates(config, rng, v_pref, n)
    return square_candidates(config, rng, v_pref, n)


def circle_candidates(
    config: CrowdNavConfig, rng: np.random.Generator, v_pref: float, n: int
) -> tuple[np.ndarray, np.ndarray]:
    """Circle crossing: n (start, goal) pairs on the circle of radius ``circle_radius``, each (n, 2)."""
    u = rng.random((n, 3))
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


def square_candidates(
    config: CrowdNavConfig, rng: np.random.Generator, v_pref: float, n: int
) -> tuple[np.ndarray, np.ndarray]:
    """Square crossing: n (start, goal) pairs across the ``square_width`` square, each (n, 2)."""
    u = rng.random((n, 5))
    sign = np.where(u[:, 0] > 0.5, 1.0, -1.0)
    w = config.square_width
    start = np.stack([u[:, 1] * w * 0.5 * sign, (u[:, 2] - 0.5) * w], axis=1)
    goal = np.stack([u[:, 3] * w * 0.5 * -sign, (u[:, 4] - 0.5) * w], axis=1)
    return start, goal


#: Rounds of at most _SCALAR_ROUND candidates against at most _SCALAR_REFS placed points are checked
#: one by one in Python, stopping at the first that fits (sparse crowds take the first candidate);
#: larger rounds, and dense crowds, whose candidates are mostly rejected, are checked as arrays.
_SCALAR_ROUND = 32
_SCALAR_REFS = 24

Refs = list[tuple[float, float, float]]  # (x, y, squared clearance) of each placed point


def _first_clear(starts: list, goals: list, start_refs: Refs, goal_refs: Refs, blocked: list | None) -> int:
    """Index of the first candidate whose start keeps its clearance from every start ref and whose
    goal from every goal ref (``blocked``: candidates already rejected), or -1. A point is too
    close to a ref when dx * dx + dy * dy < clearance * clearance (in this order of operations,
    as :func:`_too_close` does it on arrays)."""
    for m, ((sx, sy), (gx, gy)) in enumerate(zip(starts, goals)):
        if blocked is not None and blocked[m]:
            continue
        for rx, ry, c2 in start_refs:
            dx, dy = sx - rx, sy - ry
            if dx * dx + dy * dy < c2:
                break
        else:
            for rx, ry, c2 in goal_refs:
                dx, dy = gx - rx, gy - ry
                if dx * dx + dy * dy < c2:
                    break
            else:
                return m
    return -1


def _too_close(points: np.ndarray, refs: tuple[np.ndarray, np.ndarray, np.ndarray] | None) -> np.ndarray:
    """(B,) True where a candidate point (B, 2) is too close to any ref; refs as (1, M) arrays of x,
    y and squared clearance (None: no refs)."""
    if refs is None:
        return np.zeros(points.shape[0], dtype=bool)
    rx, ry, c2 = refs
    dx = points[:, 0:1] - rx
    dx *= dx
    dy = points[:, 1:2] - ry
    dy *= dy
    dx += dy
    return (dx < c2).any(axis=1)


def _ref_arrays(refs: Refs) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    return tuple(np.array(col, dtype=np.float64)[None, :] for col in zip(*refs)) if refs else None


def _place(
    config: CrowdNavConfig,
    rng: np.random.Generator,
    radius: float,
    v_pref: float,
    starts: np.ndarray,
    goals: np.ndarray,
    radii: np.ndarray,
    what: str,
    index: int = 0,
    rules: SpawnRules | None = None,
    mirrored: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Draw a start and goal for one agent that keep clearance from the placed ones.

    mirrored: the placed starts and goals are symmetric about the origin and so are the drawn
    pairs (see :class:`SpawnRules`), so goals need no test of their own. Small rounds are checked
    in Python, large ones as arrays, with the same operations.
    """
    rules = crossing_rules(config) if rules is None else rules
    sep = config.human_separation
    squared = [c * c for c in [radius + r + sep for r in radii.tolist()]]  # the arrays' (radius + radii + sep) ** 2
    obstacle_clear = radius + sep
    placed_starts, placed_goals = starts.tolist(), goals.tolist()
    if rules.pairwise_all:
        start_refs = [(x, y, c2) for (x, y), c2 in zip(placed_starts + placed_goals, squared + squared)]
        goal_refs = [] if mirrored else start_refs
    else:
        start_refs = [(x, y, c2) for (x, y), c2 in zip(placed_starts, squared)]
        goal_refs = [(x, y, c2) for (x, y), c2 in zip(placed_goals, squared)]
    ref_arrays = None  # made on the first round checked as arrays
    scalar = len(start_refs) + len(goal_refs) <= _SCALAR_REFS
    tried, batch = 0, _FIRST_BATCH
    # keep each round's (candidates x placed agents) distance matrix to about 1e6 entries
    max_batch = max(_FIRST_BATCH, min(_MAX_BATCH, 1_000_000 // max(1, 2 * len(radii))))
    while tried < config.spawn_max_attempts:
        n = min(batch, config.spawn_max_attempts - tried)
        tried += n
        batch = min(2 * batch, max_batch)
        start, goal = rules.draw(config, rng, v_pref, n)
        blocked = None
        if rules.edges.shape[0]:
            blocked = points_clearance(start, rules.edges, list(rules.polygons)) < obstacle_clear
            blocked |= points_clearance(goal, rules.edges, list(rules.polygons)) < obstacle_clear
        if n <= _SCALAR_ROUND and scalar:
            rejected = None if blocked is None else blocked.tolist()
            m = _first_clear(start.tolist(), goal.tolist(), start_refs, goal_refs, rejected)
        else:
            if ref_arrays is None:
                ref_arrays = _ref_arrays(start_refs), _ref_arrays(goal_refs)
            bad = _too_close(start, ref_arrays[0])
            if ref_arrays[1] is not None:
                bad |= _too_close(goal, ref_arrays[1])
            if blocked is not None:
                bad |= blocked
            m = int(bad.argmin())  # the first False, if any
            m = -1 if bad[m] else m
        if m >= 0:
            return start[m], goal[m]
    size = rules.size_setting
    raise _PlacementError(
        f"could not place {what} in the {config.scenario} scenario after {config.spawn_max_attempts} "
        f"attempts (human_num={config.human_num}, robot_num={config.robot_num}, "
        f"{size}={getattr(config, size)}): lower human_num or robot_num, raise {size}, "
        f"or raise spawn_max_attempts",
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
    for restart in range(tries):
        try:
            return (*_spawn_once(config, rng, rules), restart)
        except _PlacementError as error:
            last = error
    raise ConfigError(f"{last} (the whole scene was drawn {tries} times: the crowd is too dense to place)")


def _spawn_once(config: CrowdNavConfig, rng: np.random.Generator, rules: SpawnRules) -> tuple[AgentArrays, AgentArrays]:
    k, n = config.robot_num, config.human_num
    robots, humans = AgentArrays.empty(k), AgentArrays.empty(n)
    starts = np.zeros((k + n, 2))
    goals = np.zeros((k + n, 2))
    radii = np.zeros(k + n)
    starts[0], goals[0], radii[0] = rules.robot_start, rules.robot_goal, config.robot_radius
    for i in range(1, k):
        starts[i], goals[i] = _place(
            config, rng, config.robot_radius, config.robot_v_pref, starts[:i], goals[:i], radii[:i], f"robot {i}", i,
            rules, rules.mirrored,
        )
        radii[i] = config.robot_radius
    robots.radius[:] = config.robot_radius
    robots.v_pref[:] = config.robot_v_pref
    for j in range(n):
        i = k + j
        radius, v_pref = _human_attributes(config, rng)
        starts[i], goals[i] = _place(
            config, rng, radius, v_pref, starts[:i], goals[:i], radii[:i], f"human {j}", i, rules, rules.mirrored
        )
        radii[i] = radius
        humans.radius[j], humans.v_pref[j] = radius, v_pref
    robots.position[:], robots.goal[:] = starts[:k], goals[:k]
    humans.position[:], humans.goal[:] = starts[k:], goals[k:]
    # Robots face their goal (robot 0: +y, theta = pi/2); humans too.
    for agents in (robots, humans):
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
    others = np.ones(len(humans), dtype=bool)
    others[index] = False
    pos = np.concatenate([robots.position, humans.position[others]])
    goal = np.concatenate([robots.goal, humans.goal[others]])
    radii = np.concatenate([robots.radius, humans.radius[others]])
    try:
        start, new_goal = _place(
            config, rng, float(humans.radius[index]), float(humans.v_pref[index]), pos, goal, radii,
            f"human {index} (respawn)", rules=rules,
        )
    except _PlacementError:
        return False
    humans.position[index], humans.goal[index] = start, new_goal
    humans.velocity[index] = 0.0
    d = new_goal - start
    humans.theta[index] = math.atan2(d[1], d[0])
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
