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

__all__ = ["CrowdSim", "StepResult"]


@dataclass
class StepResult:
    """What one step did, per robot (arrays of length robot_num; inactive robots get 0 / none).

    reward: (K,) float. terms: named reward terms, each (K,). event: K strings from
    ``crowdnav_env.reward.EVENTS``. min_dist: (K,) smallest boundary distance in m to any other
    agent or obstacle during the step (``inf`` when there is none). stepped: (K,) bool, the
    robot was active during this step. terminated: (K,) bool, success or collision.
    truncated: bool, the time limit was reached.
    """

    reward: np.ndarray
    terms: dict[str, np.ndarray]
    event: list[str]
    min_dist: np.ndarray
    stepped: np.ndarray
    terminated: np.ndarray
    truncated: bool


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
        self.world = World(np.concatenate([self.robots.radius, self.humans.radius]))
        self._sync_world()

    def _sync_world(self) -> None:
        self.world.sync(np.concatenate([self.robots.position, self.humans.position]))

    def step(self, robot_actions: np.ndarray) -> StepResult:
        """Advance one step. robot_actions: (K, 2) continuous actions (see kinematics); rows of
        inactive robots are ignored. Returns the per-robot :class:`StepResult`."""
        if self._rng is None:
            raise RuntimeError("call reset() before step()")
        cfg = self.config
        dt = cfg.time_step
        robots, humans, active = self.robots, self.humans, self.robot_active
        k = cfg.robot_num

        human_vel = self.human_policy.velocities(humans, robots, active)  # 1.
        robot_vel, robot_theta = action_to_velocity(cfg.kinematics, robot_actions, robots.theta, robots.v_pref)  # 2.
        robot_vel[~active] = 0.0
        robot_theta = np.where(active, robot_theta, robots.theta)

        positions = np.concatenate([robots.position, humans.position])  # 3.
        velocities = np.concatenate([robot_vel, human_vel])
        min_dist = np.full(k, math.inf)
        humans_idx = np.arange(k, k + cfg.human_num)
        live = np.flatnonzero(active)
        for i in live.tolist():
            others = humans_idx if k == 1 else np.concatenate([live[live != i], humans_idx])
            if others.size:
                min_dist[i] = float(self.world.agent_clearance(positions, velocities, i, others, dt).min())
            if self.world.has_static:
                min_dist[i] = min(min_dist[i], self.world.static_clearance(robots.position[i], robot_vel[i], robots.radius[i], dt))

        end = robots.position + robot_vel * dt  # 4.
        reached = np.hypot(*(end - robots.goal).T) < robots.radius

        self.step_count += 1
        truncated = self.step_count >= cfg.max_steps
        reward = np.zeros(k)
        terms = {name: np.zeros(k) for name in ("success", "collision", "discomfort")}
        event = [EVENT_NONE] * k
        terminated = np.zeros(k, dtype=bool)
        for i in live.tolist():  # 5. and 6.
            reward[i], t = self.reward_fn.scalar(min_dist[i], bool(reached[i]))
            for name, value in t.items():
                terms[name][i] = value
            if min_dist[i] < 0.0:
                event[i] = EVENT_COLLISION
            elif reached[i]:
                event[i] = EVENT_SUCCESS
            elif truncated:
                event[i] = EVENT_TIMEOUT
            terminated[i] = event[i] in (EVENT_COLLISION, EVENT_SUCCESS)

        robots.position = np.where(active[:, None], end, robots.position)  # 7.
        robots.velocity = robot_vel
        robots.theta = robot_theta
        humans.position = humans.position + human_vel * dt
        humans.velocity = human_vel
        if cfg.nonstop_human:
            gap = humans.position - humans.goal
            for j in np.flatnonzero(np.hypot(gap[:, 0], gap[:, 1]) < humans.radius).tolist():
                respawn_human(cfg, self._rng, j, humans, robots)
        stepped = active.copy()
        self.robot_active = active & ~terminated
        self._sync_world()
        return StepResult(reward, terms, event, min_dist, stepped, terminated, truncated)
