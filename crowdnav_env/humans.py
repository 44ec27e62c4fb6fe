"""Human policies: ORCA through the RVO2 library (``pyrvo``); docs/env.md, "ORCA humans".

Both policies map the state at time t to the humans' velocities for the step; neither knows the
robots' actions. Fidelity rules: the simulator state stays float64 here; each step every agent's
position, velocity and preferred velocity is written to RVO2 before ``do_step`` and only the new
velocities are read back (RVO2's own positions are single precision); the rare velocity that RVO2
returns above max_speed is scaled back to v_pref (:func:`cap_speed`). One RVO2 simulation per
env is built on reset (so per-episode radii and speeds are never stale) and reused across steps.
"""

from __future__ import annotations

import numpy as np
import pyrvo

from .config import CrowdNavConfig
from .state import AgentArrays

__all__ = ["CentralizedORCA", "DecentralizedORCA", "cap_speed", "make_human_policy", "preferred_velocity"]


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


class _ORCABase:
    """Shared parts: which robots the humans see, and the construction of RVO2 simulations.
    Subclasses build their simulations in ``_build(radii, max_speeds)`` (humans first, then the
    visible robots)."""

    def __init__(self, config: CrowdNavConfig) -> None:
        self.config = config
        self.orca = config.orca
        self._obstacles: list[list[tuple[float, float]]] = []
        self._cap = not config.legacy.uncapped_human_speed

    def set_obstacles(self, polygons, segments) -> None:
        """Static obstacles of the coming episodes' RVO2 simulations (taken at the next reset):
        convex polygons with counter-clockwise vertices and segments (two-vertex obstacles,
        which RVO2 treats as walls passable from neither side), in m."""
        self._obstacles = [[tuple(v) for v in poly] for poly in polygons] + [[tuple(a), tuple(b)] for a, b in segments]

    def _speed_limit(self, velocity: np.ndarray, v_pref: np.ndarray) -> np.ndarray:
        return cap_speed(velocity, v_pref) if self._cap else velocity

    def reset(self, humans: AgentArrays, robots: AgentArrays, robot_active: np.ndarray) -> None:
        """New simulations for this episode's agents (radii and speeds are never stale)."""
        self._visible = np.flatnonzero(robot_active) if self.config.robot_visible else np.zeros(0, dtype=int)
        self._n = len(humans)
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
        self._sim = self._new_sim(radii, max_speeds)

    def velocities(self, humans: AgentArrays, robots: AgentArrays, robot_active: np.ndarray) -> np.ndarray:
        """(n_humans, 2) velocities for the next step, m/s."""
        self._follow_robots(humans, robots, robot_active)
        n = self._n
        if n == 0:
            return np.zeros((0, 2))
        sim = self._sim
        pref = preferred_velocity(humans.position, humans.goal, humans.v_pref)
        pos, vel, prf = humans.position.tolist(), humans.velocity.tolist(), pref.tolist()
        if self._visible.size:
            pos += robots.position[self._visible].tolist()
            vel += robots.velocity[self._visible].tolist()
            prf += robots.velocity[self._visible].tolist()
        for i, (p, v, w) in enumerate(zip(pos, vel, prf)):
            sim.set_agent_position(i, p)
            sim.set_agent_velocity(i, v)
            sim.set_agent_pref_velocity(i, w)
        sim.do_step()
        get = sim.get_agent_velocity
        return self._speed_limit(np.array([get(i).to_tuple() for i in range(n)], dtype=np.float64), humans.v_pref)


class DecentralizedORCA(_ORCABase):
    """CN's variant: each human runs its own ORCA and assumes every other agent (humans and
    visible robots) keeps zero preferred velocity. One RVO2 simulation per human."""

    def _build(self, radii: np.ndarray, max_speeds: np.ndarray) -> None:
        # Simulation i holds human i first, then every other agent in index order.
        self._order = [np.array([i] + [j for j in range(len(radii)) if j != i]) for i in range(self._n)]
        self._sims = [self._new_sim(radii[o], max_speeds[o]) for o in self._order]

    def velocities(self, humans: AgentArrays, robots: AgentArrays, robot_active: np.ndarray) -> np.ndarray:
        """(n_humans, 2) velocities for the next step, m/s."""
        self._follow_robots(humans, robots, robot_active)
        n = self._n
        if n == 0:
            return np.zeros((0, 2))
        pref = preferred_velocity(humans.position, humans.goal, humans.v_pref)
        pos = np.concatenate([humans.position, robots.position[self._visible]])
        vel = np.concatenate([humans.velocity, robots.velocity[self._visible]])
        out = np.empty((n, 2))
        for i, (sim, order) in enumerate(zip(self._sims, self._order)):
            for k, (p, v) in enumerate(zip(pos[order].tolist(), vel[order].tolist())):
                sim.set_agent_position(k, p)
                sim.set_agent_velocity(k, v)
                sim.set_agent_pref_velocity(k, (0.0, 0.0))
            sim.set_agent_pref_velocity(0, tuple(pref[i].tolist()))
            sim.do_step()
            out[i] = sim.get_agent_velocity(0).to_tuple()
        return self._speed_limit(out, humans.v_pref)


def make_human_policy(config: CrowdNavConfig) -> CentralizedORCA | DecentralizedORCA:
    if config.human_policy == "orca":
        return CentralizedORCA(config)
    return DecentralizedORCA(config)
