"""The PettingZoo face of the simulator: K robots crossing one ORCA crowd.

A thin adapter over :class:`crowdnav_env.sim.CrowdSim`, like the Gymnasium env: physics, spawn,
reward and outcomes all live in the core; this module only maps agent names to robot indices,
validates action dicts, and builds the per-agent dicts.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from .actions import ActionCheck
from .config import CrowdNavConfig
from .gym_env import make_action_space, reset_options
from .kinematics import action_table
from .observation import (
    global_state,
    observation_dtype,
    observation_slots,
    observation_space,
    observe,
    obstacle_arrays,
    state_space,
)
from .render import SimRendering
from .sim import CrowdSim

__all__ = ["CrowdNavParallelEnv", "env", "parallel_env"]


class CrowdNavParallelEnv(SimRendering, ParallelEnv):
    """Multi-robot crowd navigation: K robots cross a crowd of ORCA-driven humans.

    ## Description
    The CrowdNav / MP-RGL benchmark with several robots in the same crowd. Robot ``robot_0`` has
    the benchmark start (0, -R) and goal (0, R); every other robot gets a start and goal drawn by
    the scenario with the same rules and separation as the humans (circle crossing: on the circle,
    goal opposite; square crossing: across the square). Robots always see each other; whether the
    humans see (and avoid) the robots follows ``robot_visible`` (False by default, the paper's
    setting). With ``robot_num=1`` the env reproduces the single-robot ``CrowdCircle-v0`` exactly
    (same seed, same actions, same trajectory).

    ## Agents
    ``robot_0`` ... ``robot_{K-1}``, K = ``robot_num`` (default 2). A robot that reaches its goal
    or collides (with a human or another robot) leaves ``agents`` and the world: it no longer
    moves, collides or is seen. At the time limit every remaining robot is truncated.

    ## Action Space (per agent)
    The single-robot env's, for the same settings: ``Discrete(81)`` (index 0 stops, ``1 + h*5 + s``
    is speed s along heading h) or, with ``action_type="continuous"``, its ``Box``; see
    :class:`~crowdnav_env.gym_env.CrowdNavEnv`.
    ``step`` needs an action for every live agent and for nobody else; a missing, unknown or
    finished agent, or an invalid action, raises ``ValueError`` naming it.

    ## Observation Space (per agent)
    The single-robot layout, so one single-robot policy can drive every robot. ``Dict`` of
    float32 boxes, world frame, slots = max(1, human_num + K - 1):

    | key | shape | content | unit |
    |---|---|---|---|
    | robot | (9,) | own px, py, vx, vy, radius, gx, gy, v_pref, theta | m, m/s, m, m, m/s, rad |
    | humans | (slots, 5) | px, py, vx, vy, radius of each human, then of each other robot | m, m/s, m |
    | mask | (slots,) | 1 for a real agent, 0 for padding or a robot that has left | - |

    ## Rewards
    Per robot, the single env's reward function: success ``success_reward`` (+1), collision
    ``collision_penalty`` (-0.25), discomfort ``(d_min - discomfort_dist) * factor * dt`` when
    the smallest boundary distance to any human or other live robot is below ``discomfort_dist``.

    ## Episode End
    Per robot: terminated on success or collision (collision wins), truncated at ``time_limit``.
    The episode ends when ``agents`` is empty.

    ## Global state
    ``state()`` is a flat vector in ``state_space`` (``Box``) for centralised critics: K robot and
    N human full states (9 each: px, py, vx, vy, radius, gx, gy, v_pref, theta), the K robots'
    active flags, the padded obstacle edges (only in worlds with obstacles) and the clock in s.

    ## Info (per agent)
    After ``step``: ``is_success``, ``event`` ("success", "collision", "timeout", "none"),
    ``reward_terms``, ``min_dist`` (m, to humans and other live robots), ``time`` (s), ``step``.
    After ``reset``: ``time`` and ``step``.

    ## Arguments
    ``robot_num`` (K >= 1, default 2), ``render_mode`` (None or "rgb_array"), and every setting
    of :class:`~crowdnav_env.config.CrowdNavConfig` as a keyword (unknown or invalid values raise
    ``ConfigError``). A crowd too dense for the scenario to place raises ``ConfigError`` on
    ``reset`` after ``spawn_max_attempts`` tries per agent.

    ## Version History
    - v0 (``crowdnav_parallel_v0``): first version.
    """

    metadata: ClassVar[dict[str, Any]] = {
        "name": "crowdnav_parallel_v0",
        "render_modes": ["rgb_array"],
        "render_fps": 4,
        "is_parallelizable": True,
    }

    def __init__(self, render_mode: str | None = None, robot_num: int = 2, **kwargs: Any) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.config = cfg = CrowdNavConfig.from_kwargs(robot_num=robot_num, **kwargs)
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": round(1.0 / cfg.time_step)}
        self.sim = CrowdSim(cfg)
        self.action_table = action_table(cfg.kinematics, cfg.robot_v_pref)
        self.possible_agents = [f"robot_{i}" for i in range(cfg.robot_num)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self._slots = observation_slots(cfg.human_num, cfg.robot_num)
        # One space object per agent, made once: observation_space(a) is observation_space(a).
        self._dtype = observation_dtype(cfg)
        self._observation_spaces = {
            a: observation_space(cfg, self._slots, self.sim.obstacle_slots) for a in self.possible_agents
        }
        self._obstacle_obs: dict[str, np.ndarray] = {}
        #: the Box of :meth:`state` (one object, made once)
        self.state_space = state_space(cfg, self.sim.obstacle_slots)
        # One space object per agent, so that seeding one robot's space leaves the others alone.
        self._action_spaces = {a: make_action_space(cfg) for a in self.possible_agents}
        self._action_checks = {
            a: ActionCheck(space, self.action_table, cfg.kinematics, cfg.robot_v_pref)
            for a, space in self._action_spaces.items()
        }
        self._final_event: dict[str, str] = {}
        self._np_random: np.random.Generator | None = None
        self._np_random_seed: int | None = None
        self._renderer = None

    # ------------------------------------------------------------------ spaces
    def observation_space(self, agent: str) -> spaces.Dict:
        return self._observation_spaces[self._check_name(agent)]

    def action_space(self, agent: str) -> spaces.Space:
        return self._action_spaces[self._check_name(agent)]

    def _check_name(self, agent: str) -> str:
        if agent not in self._index:
            raise ValueError(f"unknown agent {agent!r}; the agents are {self.possible_agents}")
        return agent

    # ------------------------------------------------------------------ seeding (as gymnasium.Env)
    @property
    def np_random(self) -> np.random.Generator:
        """The env's RNG, seeded by ``reset(seed=...)`` exactly as ``gymnasium.Env`` does."""
        if self._np_random is None:
            self._np_random, self._np_random_seed = seeding.np_random()
        return self._np_random

    @property
    def np_random_seed(self) -> int | None:
        if self._np_random is None:
            self._np_random, self._np_random_seed = seeding.np_random()
        return self._np_random_seed

    # ------------------------------------------------------------------ API
    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None):
        scenario = reset_options(options)
        if seed is not None:
            self._np_random, self._np_random_seed = seeding.np_random(seed)
        self.sim.reset(self.np_random, scenario)
        if self.sim.obstacle_slots:
            self._obstacle_obs = obstacle_arrays(self.sim.obstacle_edges, self.sim.obstacle_slots, self._dtype)
        self.agents = self.possible_agents[:]
        self._final_event = {}
        obs = {a: self._observe(a) for a in self.agents}
        infos = {a: {"time": 0.0, "step": 0} for a in self.agents}
        return obs, infos

    def state(self) -> np.ndarray:
        """The global state for centralised critics, a flat vector in :attr:`state_space`: every
        robot's and human's full state (px, py, vx, vy, radius, gx, gy, v_pref, theta), the robots'
        active flags, the padded obstacle edges (worlds with obstacles) and the clock in s."""
        if self.sim.scenario is None:
            raise RuntimeError("call reset() before state()")
        edges = self._obstacle_obs.get("obstacles", np.zeros((0, 4)))
        return global_state(self.sim.robots, self.sim.humans, self.sim.robot_active, edges, self.sim.time, self._dtype)

    def step(self, actions: dict[str, Any]):
        if not self.agents:
            raise RuntimeError("every robot's episode has ended; call reset() before step()")
        robot_actions = self._validate(actions)
        r = self.sim.step_rows(robot_actions)
        acted = self.agents
        obs, rewards, terminations, truncations, infos = {}, {}, {}, {}, {}
        for a in acted:
            i = self._index[a]
            event = r.event[i]
            terminated = bool(r.terminated[i])
            obs[a] = self._observe(a)
            rewards[a] = float(r.reward[i])
            terminations[a] = terminated
            truncations[a] = bool(r.truncated and not terminated)
            infos[a] = r.info(i)
            if terminations[a] or truncations[a]:
                self._final_event[a] = event
        self.agents = [a for a in acted if not (terminations[a] or truncations[a])]
        return obs, rewards, terminations, truncations, infos

    def _validate(self, actions: Any) -> list[tuple[float, float]]:
        """The K physical robot actions (a0, a1) of an action dict ((0, 0) for robots that left), or a
        ValueError naming the fault."""
        if not isinstance(actions, dict):
            raise ValueError(f"actions must be a dict from agent name to action, got {type(actions).__name__}")  # noqa: TRY004 (API errors are ValueError)
        live = set(self.agents)
        for a in actions:
            if a not in self._index:
                raise ValueError(f"action for unknown agent {a!r}; the live agents are {self.agents}")
            if a not in live:
                raise ValueError(
                    f"action for {a!r}, whose episode has ended ({self._final_event.get(a, 'done')}); "
                    f"the live agents are {self.agents}"
                )
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"no action for live agent(s) {missing}; every live agent in {self.agents} needs one")
        out = [(0.0, 0.0)] * self.config.robot_num
        for a in self.agents:
            try:
                out[self._index[a]] = self._action_checks[a](actions[a])
            except ValueError as exc:
                raise ValueError(f"{a}: {exc}") from exc
        return out

    def _observe(self, agent: str) -> dict[str, np.ndarray]:
        sim = self.sim
        obs = observe(sim.robots, sim.humans, sim.robot_active, self._index[agent], self._slots, self._dtype)
        for key, value in self._obstacle_obs.items():
            obs[key] = value.copy()
        return obs

    @property
    def gamma_step(self) -> float:
        """Per-step discount gamma ** (dt * v_pref) (0.974004 in the benchmark)."""
        return self.config.gamma_step


def parallel_env(**kwargs: Any) -> CrowdNavParallelEnv:
    """The PettingZoo ``ParallelEnv`` (``robot_num`` robots, default 2); see :class:`CrowdNavParallelEnv`."""
    return CrowdNavParallelEnv(**kwargs)


def env(**kwargs: Any):
    """The PettingZoo AEC version of :func:`parallel_env` (``parallel_to_aec``)."""
    from pettingzoo.utils.conversions import parallel_to_aec

    return parallel_to_aec(CrowdNavParallelEnv(**kwargs))
