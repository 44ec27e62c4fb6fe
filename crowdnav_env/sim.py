"""The simulator core: one crowd, ``robot_num`` robots, a step in the order of REFERENCE section 3.

:class:`CrowdSim` is the only place where physics, rewards and outcomes happen; the Gymnasium
env and the PettingZoo env are thin adapters over it. One step:

1. humans choose velocities from the state at time t (ORCA; they never see the actions);
2. each active robot's action becomes its velocity for the step;
3. collisions and the discomfort distance: every robot disc against every human disc, every
   other active robot and the static geometry, all moving linearly over [0, dt], by closest
   approach (so passing through each other inside one step is a collision);
4. goal: the robot's end position is within its radius of its goal;
5. outcome per robot: collision, then success, then timeout (the time limit);
6. the reward from :class:`~crowdnav_env.reward.RewardFunction`;
7. everyone moves (p += v dt), the clock advances, nonstop humans at their goal re-spawn.

Robots that succeed or collide leave the world (no further motion, contacts or visibility).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .config import CrowdNavConfig
from .humans import make_human_policy
from .kinematics import action_to_velocity
from .reward import EVENT_COLLISION, EVENT_NONE, EVENT_SUCCESS, EVENT_TIMEOUT, RewardFunction
from .scenarios import respawn_human, spawn
from .state import AgentArrays
from .world import World
from .geometry import min_boundary_distance

__all__ = ["CrowdSim", "StepResult"]

_NO_TERMS = {"success": 0.0, "collision": 0.0, "discomfort": 0.0}


@dataclass
class StepResult:
    """What one step did, one entry per robot (robots that had left get 0 and ``"none"``).

    reward: K floats. terms: K dicts of the named reward terms (floats summing to the reward).
    event: K strings from ``crowdnav_env.reward.EVENTS``. min_dist: K smallest boundary
    distances in m to any other agent or obstacle during the step (``inf`` with none).
    stepped: K bools, the robot was in the world during this step. terminated: K bools, success
    or collision. truncated: the time limit was reached. time: the clock in s after the step;
    step: the step count after the step.
    """

    reward: list[float]
    terms: list[dict[str, float]]
    event: list[str]
    min_dist: list[float]
    stepped: list[bool]
    terminated: list[bool]
    truncated: bool
    time: float
    step: int

    def info(self, i: int) -> dict:
        """The ``info`` dict of robot i, shared by the Gymnasium and PettingZoo faces."""
        return {
            "is_success": self.event[i] == EVENT_SUCCESS,
            "event": self.event[i],
            "reward_terms": self.terms[i],
            "min_dist": self.min_dist[i],
            "time": self.time,
            "step": self.step,
        }


class CrowdSim:
    """The crowd simulator. Build once from a config; ``reset(rng)`` starts an episode."""

    def __init__(self, config: CrowdNavConfig) -> None:
        self.config = config
        self.reward_fn = RewardFunction.from_config(config)
        self.human_policy = make_human_policy(config)
        self.robots = AgentArrays.empty(config.robot_num)
        self.humans = AgentArrays.empty(config.human_num)
        self.robot_active = np.ones(config.robot_num, dtype=bool)
        self.step_count = 0
        self._max_steps = config.max_steps
        self._rng: np.random.Generator | None = None

    @property
    def time(self) -> float:
        """The clock in s (step_count * dt)."""
        return self.step_count * self.config.time_step

    def reset(self, rng: np.random.Generator) -> None:
        """Start a new episode whose every draw comes from ``rng`` (kept for nonstop respawns)."""
        self._rng = rng
        self.robots, self.humans = spawn(self.config, rng)
        self.robot_active = np.ones(self.config.robot_num, dtype=bool)
        self._all_active = True
        self.step_count = 0
        self.human_policy.reset(self.humans, self.robots, self.robot_active)
        self._build_world()

    # RVO2 simulations and pymunk spaces do not pickle; both are rebuilt from the state, which
    # is exact because every step writes the whole state into them before using them.
    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state.pop("world", None)
        state["human_policy"] = None
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self.human_policy = make_human_policy(self.config)
        if self._rng is not None:
            self.human_policy.reset(self.humans, self.robots, self.robot_active)
            self._build_world()

    def _build_world(self) -> None:
        """The pymunk world for the current agents (call after editing the state by hand). The
        previous episode's space is reused only when every radius is the same."""
        self._radii = np.concatenate([self.robots.radius, self.humans.radius])
        self._all_active = bool(self.robot_active.all())
        self._update_exclusions()
        world = getattr(self, "world", None)
        if world is None or not np.array_equal(world.radii, self._radii):
            self.world = World(self._radii)
        self._sync_world()

    def _sync_world(self) -> None:
        self.world.sync(self.robots.position, self.humans.position)

    def _update_exclusions(self) -> None:
        """(K, K + N) True for pairs that cannot touch: a robot and itself, and robots that left."""
        k = self.config.robot_num
        excluded = np.zeros((k, k + self.config.human_num), dtype=bool)
        excluded[:, :k] = ~self.robot_active[None, :]
        excluded[np.arange(k), np.arange(k)] = True
        self._excluded = excluded

    def step(self, robot_actions: np.ndarray) -> StepResult:
        """Advance one step. robot_actions: (K, 2) continuous actions (see kinematics); rows of
        inactive robots are ignored. Returns the per-robot :class:`StepResult`."""
        if self._rng is None:
            raise RuntimeError("call reset() before step()")
        cfg = self.config
        dt = cfg.time_step
        robots, humans, active = self.robots, self.humans, self.robot_active
        k = cfg.robot_num
        all_active = self._all_active

        human_vel = self.human_policy.velocities(humans, robots, active)  # 1.
        robot_vel, robot_theta = action_to_velocity(cfg.kinematics, robot_actions, robots.theta, robots.v_pref)  # 2.
        if not all_active:
            robot_vel[~active] = 0.0
            robot_theta = np.where(active, robot_theta, robots.theta)

        # 3. every robot against every agent, one broadcast: gaps (K, K + N)
        if k + cfg.human_num > 1:
            positions = np.concatenate([robots.position, humans.position])
            velocities = np.concatenate([robot_vel, human_vel])
            gaps = min_boundary_distance(
                positions[:k, None], velocities[:k, None], self._radii[:k, None],
                positions[None], velocities[None], self._radii[None], dt,
            )
            gaps[self._excluded] = math.inf
            min_dist = gaps.min(axis=1)
        else:
            min_dist = np.full(k, math.inf)
        if self.world.has_static:
            for i in np.flatnonzero(active).tolist():
                min_dist[i] = min(min_dist[i], self.world.static_clearance(robots.position[i], robot_vel[i], robots.radius[i], dt))
        if not all_active:
            min_dist[~active] = math.inf

        end = robots.position + robot_vel * dt  # 4. (robots that left have zero velocity)

        self.step_count += 1  # 5. and 6., per robot in plain Python: K is small
        truncated = self.step_count >= self._max_steps
        reward, terms, event, terminated = [], [], [], []
        min_dist, stepped = min_dist.tolist(), active.tolist()
        for (ex, ey), (gx, gy), r, d, a in zip(end.tolist(), robots.goal.tolist(), robots.radius.tolist(), min_dist, stepped):
            reached = a and math.hypot(ex - gx, ey - gy) < r
            t = self.reward_fn.terms(d, reached) if a else dict(_NO_TERMS)
            reward.append(self.reward_fn.total(t))
            terms.append(t)
            event.append(
                EVENT_COLLISION if d < 0.0 else EVENT_SUCCESS if reached else EVENT_TIMEOUT if (truncated and a) else EVENT_NONE
            )
            terminated.append(d < 0.0 or reached)

        robots.position = end  # 7.
        robots.velocity = robot_vel
        robots.theta = robot_theta
        humans.position = humans.position + human_vel * dt
        humans.velocity = human_vel
        if cfg.nonstop_human:
            hgap = humans.position - humans.goal
            for j in np.flatnonzero(np.hypot(hgap[:, 0], hgap[:, 1]) < humans.radius).tolist():
                respawn_human(cfg, self._rng, j, humans, robots)
        if any(terminated):
            self.robot_active = active & ~np.array(terminated)
            self._all_active = False
            self._update_exclusions()
        self._sync_world()
        return StepResult(reward, terms, event, min_dist, stepped, terminated, truncated, self.time, self.step_count)
