"""The simulator core: one crowd, ``robot_num`` robots, a step in the order of docs/env.md ("One step").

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
from .generators import ScenarioGenerator, resolve_generator, scenario_from_arrays
from .geometry import smallest_gap
from .humans import make_human_policy
from .kinematics import action_to_velocity_rows
from .observation import observe, state_bounds
from .obstacle_geometry import path_clearance
from .reward import EVENT_COLLISION, EVENT_NONE, EVENT_SUCCESS, EVENT_TIMEOUT, RewardFunction
from .scenario import Scenario
from .scenarios import respawn_human
from .state import HUMAN_STATE_DIM, ROBOT_STATE_DIM, AgentArrays
from .world import World

__all__ = ["CrowdSim", "StepResult"]

_NO_TERMS = {"success": 0.0, "collision": 0.0, "discomfort": 0.0}


@dataclass
class StepResult:
    """What one step did, one entry per robot (robots that had left get 0 and ``"none"``).

    reward: K floats. terms: K dicts of the named reward terms (floats summing to the reward).
    event: K strings from ``crowdnav_env.reward.EVENTS``. min_dist: K smallest boundary
    distances in m to any other agent or obstacle during the step (``inf`` with none).
    min_dist_agents, min_dist_obstacles: the same split into agents (humans and other robots,
    what the discomfort term reads) and static obstacles; None in worlds without obstacles.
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
    min_dist_agents: list[float] | None = None
    min_dist_obstacles: list[float] | None = None

    def info(self, i: int) -> dict:
        """The ``info`` dict of robot i, shared by the Gymnasium and PettingZoo faces."""
        info = {
            "is_success": self.event[i] == EVENT_SUCCESS,
            "event": self.event[i],
            "reward_terms": self.terms[i],
            "min_dist": self.min_dist[i],
            "time": self.time,
            "step": self.step,
        }
        if self.min_dist_obstacles is not None:
            info["min_dist_agents"] = self.min_dist_agents[i]
            info["min_dist_obstacles"] = self.min_dist_obstacles[i]
        return info


class CrowdSim:
    """The crowd simulator. Build once from a config; ``reset(rng)`` starts an episode."""

    def __init__(self, config: CrowdNavConfig) -> None:
        self.config = config
        self.generator = resolve_generator(config)
        self.generator.check_density(config)  # a config accepted here places its crowd on every reset
        #: rows of the observation's padded obstacle array (0: the world has no obstacles)
        self.obstacle_slots = self.generator.obstacle_slots(config)
        self._scenario: Scenario | None = None
        #: copies of the spawned (robots, humans) whose Scenario is made on demand (worlds without obstacles)
        self._initial: tuple[AgentArrays, AgentArrays] | None = None
        self._plain_rules = None  # the generator's spawn rules without obstacles, made once
        self._rules = None  # the current episode's spawn rules (set by each reset)
        self.obstacle_edges = np.zeros((0, 4))
        self.reward_fn = RewardFunction.from_config(config)
        self.human_policy = make_human_policy(config)
        self.robots = AgentArrays.empty(config.robot_num)
        self.humans = AgentArrays.empty(config.human_num)
        self.robot_active = np.ones(config.robot_num, dtype=bool)
        self.step_count = 0
        self._max_steps = config.max_steps
        # settings the step reads, looked up once (the config is frozen)
        self._dt, self._kinematics, self._nonstop = config.time_step, config.kinematics, config.nonstop_human
        self._k = config.robot_num
        self._previous_velocity = config.legacy.previous_velocity_collision
        self._early_time_limit = config.legacy.early_time_limit
        self._rng: np.random.Generator | None = None
        self._block: np.ndarray | None = None  # see _set_block
        self._ones: dict[type, np.ndarray] = {}  # the one-robot observation's mask, by dtype

    @property
    def time(self) -> float:
        """The clock in s (step_count * dt)."""
        return self.step_count * self.config.time_step

    @property
    def spawn_rules(self):
        """The current episode's spawn rules (what nonstop re-spawns keep clear of); None before the first reset."""
        return self._rules

    @property
    def scenario(self) -> Scenario | None:
        """The current episode's initial state (None before the first reset)."""
        if self._scenario is None and self._initial is not None:
            self._scenario = scenario_from_arrays(*self._initial)
        return self._scenario

    def reset(self, rng: np.random.Generator, scenario: Scenario | None = None) -> None:
        """Start a new episode: ``scenario`` when given, else one drawn by the config's generator
        from ``rng`` (kept for nonstop respawns either way).

        A drawn episode without obstacles starts from the spawned arrays themselves, which are
        exactly what loading their :class:`Scenario` gives (its floats are the arrays' values);
        :attr:`scenario` is then made when first read.
        """
        self._rng = rng
        gen = self.generator
        if scenario is not None:
            self.check_scenario(scenario)
        elif type(gen).generate is not ScenarioGenerator.generate:  # a generator's own generate(): its Scenario
            scenario = gen.generate(rng, self.config)
        else:
            robots, humans, polygons, segments = gen.generate_arrays(rng, self.config)
            if not polygons and not segments:
                if self._plain_rules is None:
                    self._plain_rules = gen.spawn_rules(self.config)
                self._scenario, self._initial = None, (robots.copy(), humans.copy())
                self._start(robots, humans, (), (), np.zeros((0, 4)), self._plain_rules)
                return
            scenario = scenario_from_arrays(robots, humans, polygons, segments)
        self._load(scenario)

    def check_scenario(self, scenario: Scenario) -> None:
        """Raise ValueError when ``scenario`` does not fit this simulator's config and spaces."""
        cfg = self.config
        if not isinstance(scenario, Scenario):
            raise ValueError(f"scenario must be a crowdnav_env.Scenario, got {type(scenario).__name__}")  # noqa: TRY004
        if len(scenario.robots) != cfg.robot_num or len(scenario.humans) != cfg.human_num:
            raise ValueError(
                f"scenario has {len(scenario.robots)} robot(s) and {len(scenario.humans)} human(s); this env needs "
                f"robot_num={cfg.robot_num} and human_num={cfg.human_num}"
            )
        edges = scenario.obstacle_segments().shape[0]
        if edges > self.obstacle_slots:
            raise ValueError(
                f"scenario has {edges} obstacle edges; this env's observation holds {self.obstacle_slots} "
                f"(scenario={cfg.scenario!r}); use a world with obstacles such as CrowdObstacles-v0"
            )
        p, v, r = state_bounds(cfg)
        extent = p - v * cfg.time_limit - 1.0
        pts = scenario.points()
        if pts.size and np.abs(pts).max() > extent:
            raise ValueError(
                f"scenario coordinates must lie within +-{extent:g} m for this config, got up to {np.abs(pts).max():g}"
            )
        for h in scenario.humans:
            if h.radius > r or h.v_pref > v:
                raise ValueError(
                    f"scenario human radius {h.radius} / v_pref {h.v_pref} exceed this config's bounds "
                    f"{r:g} m / {v:g} m/s"
                )

    def _load(self, scenario: Scenario) -> None:
        cfg = self.config
        self._scenario, self._initial = scenario, None
        robots, humans = AgentArrays.empty(cfg.robot_num), AgentArrays.empty(cfg.human_num)
        robots.position[:] = [r.start for r in scenario.robots]
        robots.goal[:] = [r.goal for r in scenario.robots]
        robots.theta[:] = [r.theta for r in scenario.robots]
        robots.radius[:] = cfg.robot_radius
        robots.v_pref[:] = cfg.robot_v_pref
        if scenario.humans:
            humans.position[:] = [h.start for h in scenario.humans]
            humans.goal[:] = [h.goal for h in scenario.humans]
            humans.radius[:] = [h.radius for h in scenario.humans]
            humans.v_pref[:] = [h.v_pref for h in scenario.humans]
            d = humans.goal - humans.position
            humans.theta[:] = np.arctan2(d[:, 1], d[:, 0])
        self._start(robots, humans, scenario.polygons, scenario.segments, scenario.obstacle_segments(),
                    self.generator.spawn_rules(cfg, scenario.polygons, scenario.segments))

    def _start(self, robots: AgentArrays, humans: AgentArrays, polygons, segments, edges: np.ndarray, rules) -> None:
        """Begin the episode of these states (taken over, not copied) and static obstacles."""
        cfg = self.config
        self.robots, self.humans = robots, humans
        self._block = None
        self.obstacle_edges = edges
        self._rules = rules
        self.human_policy.set_obstacles(polygons, segments)
        self.robot_active = np.ones(cfg.robot_num, dtype=bool)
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
        if self.scenario is not None:
            self.human_policy.set_obstacles(self.scenario.polygons, self.scenario.segments)
        if self._rng is not None:
            self.human_policy.reset(self.humans, self.robots, self.robot_active)
            self._build_world()

    def _build_world(self) -> None:
        """The pymunk world for the current agents (call after editing the state by hand). The
        previous episode's space is reused only when every radius is the same."""
        self._radii = np.concatenate([self.robots.radius, self.humans.radius])
        self._all_active = bool(self.robot_active.all())
        world = getattr(self, "world", None)
        if world is None or not np.array_equal(world.radii, self._radii):
            self.world = World(self._radii)
        self._sync_world()

    def _set_block(self, rows: np.ndarray) -> None:
        """Make the state arrays views of one new flat float64 block: the robots' K rows of px, py,
        vx, vy, radius, gx, gy, v_pref, theta, then the humans' N rows of px, py, vx, vy, radius
        (their goals, v_pref and headings stay the arrays they are). The observation of one robot
        is then one cast of this block (:meth:`observation`)."""
        split = self._k * ROBOT_STATE_DIM
        r = rows[:split].reshape(-1, ROBOT_STATE_DIM)
        h = rows[split:].reshape(-1, HUMAN_STATE_DIM)
        robots, humans = self.robots, self.humans
        robots.position, robots.velocity, robots.radius = r[:, 0:2], r[:, 2:4], r[:, 4]
        robots.goal, robots.v_pref, robots.theta = r[:, 5:7], r[:, 7], r[:, 8]
        humans.position, humans.velocity, humans.radius = h[:, 0:2], h[:, 2:4], h[:, 4]
        self._block = rows

    def observation(self, index: int, slots: int, dtype: type) -> dict[str, np.ndarray]:
        """:func:`~crowdnav_env.observation.observe` of robot ``index``, the same arrays: with one
        robot and state arrays that are still the views of the last step's block (in-place edits
        write through to it), one cast of the block; otherwise ``observe`` itself."""
        block = self._block
        if block is not None and self._k == 1 and slots == self.config.human_num >= 1:
            robots, humans = self.robots, self.humans
            if (robots.position.base is block and robots.velocity.base is block and robots.radius.base is block
                    and robots.goal.base is block and robots.v_pref.base is block and robots.theta.base is block
                    and humans.position.base is block and humans.velocity.base is block
                    and humans.radius.base is block):
                ones = self._ones.get(dtype)
                if ones is None:
                    ones = self._ones[dtype] = np.ones(slots, dtype=dtype)
                cast = block.astype(dtype)  # new on every call: an observation never changes later
                humans_rows = cast[ROBOT_STATE_DIM:].reshape(slots, HUMAN_STATE_DIM)
                return {"robot": cast[:ROBOT_STATE_DIM], "humans": humans_rows, "mask": ones.copy()}
        return observe(self.robots, self.humans, self.robot_active, index, slots, dtype)

    def _sync_world(self) -> None:
        self.world.sync(self.robots.position, self.humans.position)

    def step(self, robot_actions: np.ndarray) -> StepResult:
        """Advance one step. robot_actions: (K, 2) continuous actions (see kinematics); rows of
        inactive robots are ignored. Returns the per-robot :class:`StepResult`."""
        k = self.config.robot_num
        a = np.asarray(robot_actions, dtype=np.float64)
        if a.shape != (k, 2):
            raise ValueError(f"robot_actions must have shape ({k}, 2), got {a.shape}")
        return self.step_rows(a.tolist())

    def step_rows(self, robot_actions: list) -> StepResult:
        """:meth:`step` with the K actions as (a0, a1) pairs of Python floats (what the Gymnasium
        env's action check makes), the same numbers without the array round trip.

        The step runs on Python floats read once from the state arrays (``tolist``): with a few
        agents NumPy's cost per call, not arithmetic, is what a step costs. Every formula is the
        array version's, operation for operation (``np.hypot`` where it used it), so the results
        are bit for bit those of the vectorised code; the state arrays are replaced, never
        written in place, so arrays taken from an earlier step stay as they were.
        """
        if self._rng is None:
            raise RuntimeError("call reset() before step()")
        dt = self._dt
        robots, humans, active = self.robots, self.humans, self.robot_active
        k, all_active = self._k, self._all_active
        if len(robot_actions) != k:
            raise ValueError(f"robot_actions must hold {k} action(s), got {len(robot_actions)}")
        act = active.tolist()

        hpos, hvel = humans.position.tolist(), humans.velocity.tolist()
        hrad = humans.radius.tolist()
        human_vel = self.human_policy.velocity_rows(  # 1.
            humans, robots, active, hpos, hvel, humans.goal.tolist(), humans.v_pref.tolist()
        )
        rpos, rrad, rvp = robots.position.tolist(), robots.radius.tolist(), robots.v_pref.tolist()
        theta = robots.theta.tolist()
        robot_vel, robot_theta = action_to_velocity_rows(self._kinematics, robot_actions, theta, rvp)  # 2.
        if not all_active:
            robot_vel = [v if a else (0.0, 0.0) for v, a in zip(robot_vel, act)]
            robot_theta = [t if a else t0 for t, t0, a in zip(robot_theta, theta, act)]

        # 3. every robot against every other agent (closest approach over the step)
        # the originals tested collisions with the humans' previous-step velocities
        seen_vel = hvel if self._previous_velocity else human_vel
        min_dist = []
        for i, ((x, y), (vx, vy), r) in enumerate(zip(rpos, robot_vel, rrad)):
            if not act[i]:
                min_dist.append(math.inf)
            elif k == 1:
                min_dist.append(smallest_gap(x, y, vx, vy, r, hpos, seen_vel, hrad, dt))
            else:
                peers = [j for j in range(k) if j != i and act[j]]
                min_dist.append(smallest_gap(
                    x, y, vx, vy, r, [rpos[j] for j in peers] + hpos, [robot_vel[j] for j in peers] + seen_vel,
                    [rrad[j] for j in peers] + hrad, dt,
                ))

        end = [(p[0] + v[0] * dt, p[1] + v[1] * dt) for p, v in zip(rpos, robot_vel)]  # 4.
        agent_dist = obstacle_dist = None
        reward_dist = min_dist
        if self.obstacle_edges.shape[0]:
            # the robot's swept disc against every obstacle edge, exactly (no sampling in time)
            obstacle_dist = [
                path_clearance(np.array(rpos[i]), np.array(end[i]), rrad[i], self.obstacle_edges) if a else math.inf
                for i, a in enumerate(act)
            ]
            agent_dist = min_dist
            # what the reward reads: an obstacle contact is a collision, discomfort is about agents
            reward_dist = [o if o < 0.0 else d for o, d in zip(obstacle_dist, agent_dist)]
            min_dist = [o if o < d else d for o, d in zip(obstacle_dist, agent_dist)]

        self.step_count += 1  # 5. and 6., per robot in plain Python: K is small
        truncated = self.step_count >= self._max_steps
        # the originals checked their (earlier) time limit before collision and success
        timeout_first = truncated and self._early_time_limit
        reward, terms, event, terminated = [], [], [], []
        rgoal = robots.goal.tolist()
        for (ex, ey), (gx, gy), r, d, a in zip(end, rgoal, rrad, reward_dist, act):
            if timeout_first:
                d, a_now = math.inf, False
            else:
                a_now = a
            reached = a_now and math.hypot(ex - gx, ey - gy) < r
            t = self.reward_fn.terms(d, reached) if a_now else dict(_NO_TERMS)
            reward.append(self.reward_fn.total(t))
            terms.append(t)
            event.append(EVENT_COLLISION if d < 0.0 else EVENT_SUCCESS if reached
                         else EVENT_TIMEOUT if (truncated and a) else EVENT_NONE)
            terminated.append(d < 0.0 or reached)

        # 7. the new state, in one new block whose views the state arrays become
        flat = []
        for (ex, ey), (u, w), r, (gx, gy), vp, th in zip(end, robot_vel, rrad, rgoal, rvp, robot_theta):
            flat += (ex, ey, u, w, r, gx, gy, vp, th)
        for (x, y), (u, w), r in zip(hpos, human_vel, hrad):
            flat += (x + u * dt, y + w * dt, u, w, r)
        self._set_block(np.array(flat, dtype=np.float64))
        if self._nonstop:
            cfg = self.config
            hgap = humans.position - humans.goal
            for j in np.flatnonzero(np.hypot(hgap[:, 0], hgap[:, 1]) < humans.radius).tolist():
                respawn_human(cfg, self._rng, j, humans, robots, self._rules)
        if any(terminated):
            self.robot_active = active & ~np.array(terminated)
            self._all_active = False
        self._sync_world()
        return StepResult(reward, terms, event, min_dist, act, terminated, truncated, self.step_count * dt,
                          self.step_count, agent_dist, obstacle_dist)
