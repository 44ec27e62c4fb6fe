"""Human policies: ORCA through the RVO2 library (``pyrvo``); docs/env.md, "ORCA humans".

Both policies map the state at time t to the humans' velocities for the step; neither knows the
robots' actions. Fidelity rules: the simulator state stays float64 here; each step every agent's
position, velocity and preferred velocity is in RVO2 before ``do_step`` (written, except a
velocity RVO2 already holds bit for bit: its own output of the last step) and only the new
velocities are read back (RVO2's own positions are single precision); the rare velocity that RVO2
returns above max_speed is scaled back to v_pref (:func:`cap_speed`). One RVO2 simulation per
env is built on reset (so per-episode radii and speeds are never stale) and reused across steps.
"""

from __future__ import annotations

import math
from itertools import chain, islice

import numpy as np
import pyrvo

from .config import CrowdNavConfig
from .state import AgentArrays

__all__ = [
    "CentralizedORCA", "DecentralizedORCA", "cap_speed", "cap_speed_rows", "make_human_policy", "orca_step_crowds",
    "preferred_velocity", "preferred_velocity_rows",
]


#: Relative overshoot of v_pref left alone: RVO2's single-precision velocities exceed max_speed by
#: float32 rounding (~1e-7) in about a fifth of the steps; rescaling those would only break
#: bit-for-bit fidelity with the original trajectories.
SPEED_TOLERANCE = 1e-6


def cap_speed(velocity: np.ndarray, v_pref: np.ndarray) -> np.ndarray:
    """Scale velocities (n, 2) faster than v_pref (n,) (beyond :data:`SPEED_TOLERANCE`) down to
    v_pref, in place, and return them.

    RVO2 solves its linear programs in single precision, and when inflated discs overlap its
    escape velocities can exceed max_speed (by ~1e-4 relative in the benchmark, by ~12% with a
    1 m orca.radius_margin); a human never moves faster than its v_pref (1 + 1e-6) here.
    """
    speed = np.hypot(velocity[:, 0], velocity[:, 1])
    fast = speed > v_pref * (1.0 + SPEED_TOLERANCE)
    if fast.any():
        velocity[fast] *= (v_pref[fast] / speed[fast])[:, None]
    return velocity


def preferred_velocity(position: np.ndarray, goal: np.ndarray, v_pref: np.ndarray) -> np.ndarray:
    """(n, 2) preferred velocities in m/s: towards the goal at v_pref when farther than 1 m,
    (goal - position) * v_pref when closer (slowing down on arrival)."""
    d = goal - position
    dist = np.hypot(d[:, 0], d[:, 1])
    # v_pref / max(dist, 1): v_pref / dist beyond 1 m, exactly v_pref within it
    return d * (v_pref / np.maximum(dist, 1.0))[:, None]


#: A speed whose square is below (limit * (1 - _CERTAIN))^2 is below the limit whatever the rounding
#: of hypot and of the square (a few ulp, ~1e-16 relative), so np.hypot is needed only for the rest.
_CERTAIN = 1e-9
_SPEED_FACTOR = 1.0 + SPEED_TOLERANCE


def cap_speed_rows(velocity: list, v_pref: list) -> list:
    """:func:`cap_speed` on a list of n (vx, vy) pairs and n v_pref floats: the same numbers, with
    ``np.hypot`` evaluated only for the rare velocity near or above the limit. Returns the list,
    with the capped pairs replaced."""
    for i, ((vx, vy), vp) in enumerate(zip(velocity, v_pref)):
        limit = vp * _SPEED_FACTOR
        bound = limit * (1.0 - _CERTAIN)
        if vx * vx + vy * vy < bound * bound:
            continue
        speed = float(np.hypot(vx, vy))
        if speed > limit:
            scale = vp / speed
            velocity[i] = (vx * scale, vy * scale)
    return velocity


def preferred_velocity_rows(position: list, goal: list, v_pref: list) -> list:
    """:func:`preferred_velocity` on lists (n [x, y] rows in m, n floats in m/s): n (vx, vy) pairs,
    the same numbers (one ``np.hypot`` call for all n distances, none when every human is certainly
    within 1 m of its goal: the factor is then v_pref / 1.0 = v_pref)."""
    dx = [g[0] - p[0] for p, g in zip(position, goal)]
    dy = [g[1] - p[1] for p, g in zip(position, goal)]
    if all(x * x + y * y < _NEAR_SQUARED for x, y in zip(dx, dy)):
        return [(x * vp, y * vp) for x, y, vp in zip(dx, dy, v_pref)]
    out = []
    for x, y, d, vp in zip(dx, dy, np.hypot(dx, dy).tolist(), v_pref):
        w = vp / (d if d > 1.0 else 1.0)  # np.maximum(d, 1.0)
        out.append((x * w, y * w))
    return out


#: A squared distance below this is below 1 m whatever the rounding of hypot and of the squares (a
#: few ulp), so that goal's np.maximum(hypot, 1.0) is 1.0.
_NEAR_SQUARED = (1.0 - _CERTAIN) ** 2


class _ORCABase:
    """Shared parts: which robots the humans see, and the construction of RVO2 simulations.
    Subclasses build their simulations in ``_build(radii, max_speeds)`` (humans first, then the
    visible robots)."""

    def __init__(self, config: CrowdNavConfig) -> None:
        self.config = config
        self.orca = config.orca
        self._obstacles: list[list[tuple[float, float]]] = []
        self._cap = not config.legacy.uncapped_human_speed
        #: the (vx, vy) each human's RVO2 agent holds (its output of the last do_step; None: unknown)
        self._held: list | None = None

    def set_obstacles(self, polygons, segments) -> None:
        """Static obstacles of the coming episodes' RVO2 simulations (taken at the next reset):
        convex polygons with counter-clockwise vertices and segments (two-vertex obstacles,
        which RVO2 treats as walls passable from neither side), in m."""
        self._obstacles = [[tuple(v) for v in poly] for poly in polygons] + [[tuple(a), tuple(b)] for a, b in segments]

    def reset(self, humans: AgentArrays, robots: AgentArrays, robot_active: np.ndarray) -> None:
        """New simulations for this episode's agents (radii and speeds are never stale)."""
        self._visible = np.flatnonzero(robot_active) if self.config.robot_visible else np.zeros(0, dtype=int)
        self._n = len(humans)
        self._held = None  # a new simulation: write every velocity on its first step
        self._build(
            np.concatenate([humans.radius, robots.radius[self._visible]]),
            np.concatenate([humans.v_pref, robots.v_pref[self._visible]]),
        )

    def _follow_robots(self, humans: AgentArrays, robots: AgentArrays, robot_active: np.ndarray) -> None:
        """Rebuild when a visible robot has left the world (RVO2 cannot remove agents)."""
        if self.config.robot_visible and not np.array_equal(np.flatnonzero(robot_active), self._visible):
            self.reset(humans, robots, robot_active)

    def _new_sim(self, radii: np.ndarray, max_speeds: np.ndarray) -> pyrvo.RVOSimulator:
        o = self.orca
        sim = pyrvo.RVOSimulator(
            self.config.time_step, o.neighbor_dist, o.max_neighbors, o.time_horizon, o.time_horizon_obst,
            float(self.config.human_radius + o.radius_margin), float(self.config.human_v_pref),
        )
        for r, s in zip(radii.tolist(), max_speeds.tolist()):
            sim.add_agent(
                (0.0, 0.0), o.neighbor_dist, o.max_neighbors, o.time_horizon, o.time_horizon_obst,
                r + o.radius_margin, s,
            )
        if self._obstacles:
            for vertices in self._obstacles:
                sim.add_obstacle(vertices)
            sim.process_obstacles()
        return sim


class CentralizedORCA(_ORCABase):
    """One shared ORCA simulation: every human knows its own goal and reciprocates with the others.

    Visible robots are extra RVO2 agents whose preferred velocity is their current velocity
    (the humans cannot know the robots' actions); their computed velocities are discarded.
    """

    def _build(self, radii: np.ndarray, max_speeds: np.ndarray) -> None:
        self._sim = sim = self._new_sim(radii, max_speeds)
        # the simulation's bound methods (velocity_rows, orca_step_crowds), looked up once per episode
        self._calls = (sim.set_agent_position, sim.set_agent_pref_velocity, sim.set_agent_velocity, sim.do_step,
                       sim.get_agent_velocity)

    def velocities(self, humans: AgentArrays, robots: AgentArrays, robot_active: np.ndarray) -> np.ndarray:
        """(n_humans, 2) velocities for the next step, m/s."""
        rows = self.velocity_rows(
            humans, robots, robot_active, humans.position.tolist(), humans.velocity.tolist(), humans.goal.tolist(),
            humans.v_pref.tolist(),
        )
        return np.array(rows, dtype=np.float64).reshape(len(rows), 2)

    def velocity_rows(self, humans: AgentArrays, robots: AgentArrays, robot_active: np.ndarray, position: list,
                      velocity: list, goal: list, v_pref: list) -> list:
        """:meth:`velocities` with the humans' states also given as Python lists (``position``,
        ``velocity``, ``goal``: the arrays' ``tolist()``; ``v_pref``: floats): a list of n (vx, vy)
        pairs, bit for bit the numbers of :meth:`velocities`, with few NumPy calls.

        Per human this writes its position, its preferred velocity and, only when it differs from
        the one RVO2 holds (RVO2's own output of the last ``do_step``, unless the speed cap, a
        respawn or a hand edit changed it since), its velocity: writing the same float32 value
        again would change nothing. The preferred velocities come from the arrays
        (:func:`preferred_velocity`) from :data:`ARRAY_PREFERRED_FROM` humans on, where one
        vectorised call costs less than the loop of :func:`preferred_velocity_rows`.
        """
        self._follow_robots(humans, robots, robot_active)
        n = self._n
        if n == 0:
            return []
        set_p, set_w, set_v, do_step, get = self._calls
        if n >= ARRAY_PREFERRED_FROM:
            pref = preferred_velocity(humans.position, humans.goal, humans.v_pref).tolist()
        else:
            pref = preferred_velocity_rows(position, goal, v_pref)
        held = self._held
        if held is None:
            held = [_UNKNOWN] * n
        for i, (p, (vx, vy), w, (hx, hy)) in enumerate(zip(position, velocity, pref, held)):
            set_p(i, p)
            if vx != hx or vy != hy:  # (a NaN pair is never equal: "unknown", written)
                set_v(i, (vx, vy))
            set_w(i, w)
        if self._visible.size:
            vis = self._visible
            for i, p, v in zip(range(n, n + vis.size), robots.position[vis].tolist(), robots.velocity[vis].tolist()):
                set_p(i, p)
                set_v(i, v)
                set_w(i, v)
        do_step()
        out = [get(i).to_tuple() for i in range(n)]
        # a pair with an exact zero is held as unknown: == does not tell 0.0 from -0.0
        self._held = [v if v[0] and v[1] else _UNKNOWN for v in out]
        return cap_speed_rows(out, v_pref) if self._cap else out


#: Humans from which :meth:`CentralizedORCA.velocity_rows` computes the preferred velocities as
#: arrays (measured: the list loop is as fast at 5 humans and 1.6x slower at 20).
ARRAY_PREFERRED_FROM = 8
#: The held velocity of an agent whose RVO2 velocity is not known: never equal to any velocity.
_UNKNOWN = (math.nan, math.nan)


class DecentralizedORCA(_ORCABase):
    """CN's variant: each human runs its own ORCA and assumes every other agent (humans and
    visible robots) keeps zero preferred velocity. One RVO2 simulation per human."""

    def _build(self, radii: np.ndarray, max_speeds: np.ndarray) -> None:
        # Simulation i holds human i first, then every other agent in index order.
        self._order = [[i] + [j for j in range(len(radii)) if j != i] for i in range(self._n)]
        self._sims = [self._new_sim(radii[o], max_speeds[o]) for o in self._order]

    def velocities(self, humans: AgentArrays, robots: AgentArrays, robot_active: np.ndarray) -> np.ndarray:
        """(n_humans, 2) velocities for the next step, m/s."""
        rows = self.velocity_rows(
            humans, robots, robot_active, humans.position.tolist(), humans.velocity.tolist(), humans.goal.tolist(),
            humans.v_pref.tolist(),
        )
        return np.array(rows, dtype=np.float64).reshape(len(rows), 2)

    def velocity_rows(self, humans: AgentArrays, robots: AgentArrays, robot_active: np.ndarray, position: list,
                      velocity: list, goal: list, v_pref: list) -> list:
        """:meth:`velocities` on Python lists, as :meth:`CentralizedORCA.velocity_rows`."""
        self._follow_robots(humans, robots, robot_active)
        n = self._n
        if n == 0:
            return []
        pref = preferred_velocity_rows(position, goal, v_pref)
        pos = position + robots.position[self._visible].tolist()
        vel = velocity + robots.velocity[self._visible].tolist()
        zero = (0.0, 0.0)
        out = []
        for i, (sim, order) in enumerate(zip(self._sims, self._order)):
            for k, j in enumerate(order):
                sim.set_agent_position(k, pos[j])
                sim.set_agent_velocity(k, vel[j])
                sim.set_agent_pref_velocity(k, zero)
            sim.set_agent_pref_velocity(0, pref[i])
            sim.do_step()
            out.append(sim.get_agent_velocity(0).to_tuple())
        return cap_speed_rows(out, v_pref) if self._cap else out


def orca_step_crowds(policies: list[CentralizedORCA], position: np.ndarray, pref: np.ndarray, fixes: dict,
                     robots: list | None) -> np.ndarray:
    """One RVO2 step of several crowds, each in its own :class:`CentralizedORCA` simulation (the batched
    env's humans): every human's position and preferred velocity is written, ``do_step`` runs, and the
    new velocities are read back uncapped (the caller applies :func:`cap_speed`).

    policies: C policies whose simulations were built by ``reset`` for this episode, n humans each.
    position, pref: (C, n, 2) positions in m and preferred velocities in m/s. fixes: crowd number ->
    [(human index, (vx, vy)), ...], the velocities (m/s) to write because the simulation does not
    hold them already (RVO2 keeps the velocity it computed, which is the state's unless it was capped
    or the human re-spawned, so writing it again would change nothing). robots: None, or C pairs
    (position, velocity) of the visible robot, an extra agent whose preferred velocity is its velocity
    (as :meth:`CentralizedORCA.velocity_rows`). Returns (C, n, 2) velocities in m/s, the numbers
    :meth:`CentralizedORCA.velocity_rows` reads before capping.
    """
    c_num, n = position.shape[0], position.shape[1]
    # (x, y) pairs from flat lists through zip (which reuses its tuple): no list per agent
    px, py = position.reshape(-1, 2).T.tolist()
    wx, wy = pref.reshape(-1, 2).T.tolist()
    p_pairs, w_pairs = zip(px, py), zip(wx, wy)
    out: list = []
    to_tuple = pyrvo.Vector2.to_tuple
    agents = range(n)
    visible = robots is not None
    # map() over the bound methods: the calls themselves, without a Python loop around each; any()
    # consumes a map of setters (they return None) without building anything
    for c, policy in enumerate(policies):
        set_p, set_w, set_v, do_step, get = policy._calls
        any(map(set_p, agents, islice(p_pairs, n)))
        any(map(set_w, agents, islice(w_pairs, n)))
        if fixes:
            for i, v in fixes.get(c, ()):
                set_v(i, v)
        if visible and policy._visible.size:
            p, v = robots[c]
            set_p(n, p)
            set_v(n, v)
            set_w(n, v)
        do_step()
        out += map(to_tuple, map(get, agents))
    return np.fromiter(chain.from_iterable(out), np.float64, 2 * n * c_num).reshape(c_num, n, 2)


def make_human_policy(config: CrowdNavConfig) -> CentralizedORCA | DecentralizedORCA:
    if config.human_policy == "orca":
        return CentralizedORCA(config)
    return DecentralizedORCA(config)
