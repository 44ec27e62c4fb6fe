"""The Gymnasium face of the simulator: one robot crossing an ORCA crowd."""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .actions import ActionCheck, validate_action
from .config import CrowdNavConfig
from .kinematics import N_ACTIONS, action_table
from .observation import observation_dtype, observation_slots, observation_space, obstacle_arrays
from .render import SimRendering
from .scenario import Scenario
from .sim import CrowdSim

__all__ = ["RESET_OPTIONS", "CrowdNavEnv", "make_action_space", "reset_options", "validate_action"]

#: The keys ``reset(options=...)`` accepts, with what each holds.
RESET_OPTIONS = {"scenario": "a crowdnav_env.Scenario to run instead of drawing one"}


def reset_options(options: Any) -> Scenario | None:
    """The scenario of ``reset(options=...)`` (None: draw one), or a ValueError naming a bad key."""
    if options is None:
        return None
    if not isinstance(options, dict):
        raise ValueError(  # noqa: TRY004 (Gymnasium reports bad reset arguments as ValueError)
            f"options must be a dict (or None), got {type(options).__name__}; valid keys are {sorted(RESET_OPTIONS)}"
        )
    unknown = sorted(set(options) - set(RESET_OPTIONS), key=str)
    if unknown:
        raise ValueError(f"unknown reset option(s) {unknown}; valid keys are {sorted(RESET_OPTIONS)}")
    scenario = options.get("scenario")
    if scenario is not None and not isinstance(scenario, Scenario):
        raise ValueError(
            "options['scenario'] must be a crowdnav_env.Scenario (Scenario.from_json reads one), got "
            f"{type(scenario).__name__}"
        )
    return scenario


def make_action_space(config: CrowdNavConfig) -> spaces.Space:
    """``Discrete(81)`` or the normalised continuous command ``Box(-1, 1, (2,))`` (see CrowdNavEnv)."""
    if config.action_type == "discrete":
        return spaces.Discrete(N_ACTIONS)
    return spaces.Box(-1.0, 1.0, (2,), np.float32)


class CrowdNavEnv(SimRendering, gym.Env):
    """Crowd navigation: a robot crosses a crowd of ORCA-driven humans to reach its goal.

    ## Description
    The benchmark of CrowdNav and of MP-RGL (Chen et al., IROS 2020). The robot starts at
    (0, -R) and must reach (0, R) without touching any human. Humans are driven by ORCA (RVO2)
    and by default do not see the robot, so avoidance is entirely up to the robot.
    ``CrowdCircle-v0`` is the paper's setting: circle crossing, R = 4 m, 5 humans, dt = 0.25 s,
    30 s limit, holonomic robot, invisible to the humans.

    ## Action Space
    ``action_type="discrete"`` (default): ``Discrete(81)``. Index 0 stops; index ``1 + h*5 + s``
    moves at speed number s (0..4: 0.129, 0.286, 0.478, 0.713, 1.0 m/s times v_pref) along heading
    number h (0..15, every 22.5 deg in the world frame from +x; for a unicycle robot: heading
    change ``-60 + h*8`` deg, evenly in [-60, 60]). ``CrowdNavEnv.action_table`` gives all 81.

    ``action_type="continuous"``: ``Box(-1, 1, (2,))``, a normalised command (as SB3 recommends).
    Holonomic: world-frame velocity (vx, vy) = command * v_pref in m/s; a command longer than 1
    moves at v_pref in its direction (the robot's speed limit). Unicycle: speed
    (command[0] + 1) / 2 * v_pref in m/s and heading change command[1] * 60 deg.

    An action outside the space, of the wrong shape, or with NaN raises ``ValueError``.

    ## Observation Space
    ``Dict`` of float32 boxes, world frame:

    | key | shape | content | unit |
    |---|---|---|---|
    | robot | (9,) | px, py, vx, vy, radius, gx, gy, v_pref, theta | m, m/s, m, m, m/s, rad |
    | humans | (max(1, human_num), 5) | per human: px, py, vx, vy, radius | m, m/s, m |
    | mask | (max(1, human_num),) | 1 for a real human, 0 for padding | - |

    Velocities are those of the last step (0 after reset). Holonomic robots keep theta = pi/2.

    ## Rewards
    Success (end position within the robot radius of the goal): ``success_reward`` (+1).
    Collision (the discs touch at any time during the step, closest approach in continuous
    time): ``collision_penalty`` (-0.25). Otherwise, if the smallest boundary distance d_min to
    any human during the step is below ``discomfort_dist`` (0.2 m):
    ``(d_min - discomfort_dist) * discomfort_penalty_factor * dt``. Nothing else (no progress or
    time reward). ``info["reward_terms"]`` holds the three named terms.

    ## Starting State
    Drawn by the scenario from ``reset(seed=...)``: circle crossing places humans on the circle
    of radius R with +-0.5 m noise, goals opposite; square crossing across a W x W square. See
    :mod:`crowdnav_env.scenarios`. ``crowdnav_env.benchmark_seeds("test")`` gives the 500 test seeds.

    ## Episode End
    Terminated on success or collision (collision wins when both happen in a step). Truncated
    when the clock reaches ``time_limit`` (120 steps by default) without either.

    ## Info
    ``is_success`` (bool), ``event`` ("success", "collision", "timeout" or "none"),
    ``reward_terms`` (dict), ``min_dist`` (smallest boundary distance in m to any human during the
    step; ``inf`` with no humans), ``time`` (clock in s after the step), ``step`` (step count).

    ## Arguments
    Every field of :class:`~crowdnav_env.config.CrowdNavConfig` except ``robot_num``, as a keyword
    of ``gym.make``: ``human_num``, ``time_step``, ``time_limit``, ``circle_radius``,
    ``square_width``, ``randomize_attributes``, ``nonstop_human``, ``robot_visible``,
    ``kinematics`` ("holonomic", "unicycle"), ``human_policy`` ("orca", "orca_decentralized"),
    ``action_type`` ("discrete", "continuous"), ``success_reward``, ``collision_penalty``,
    ``discomfort_dist``, ``discomfort_penalty_factor``, agent radii and speeds, ``gamma``,
    ``spawn_max_attempts``, ``orca`` (dict of ORCA parameters); plus ``render_mode``
    ("rgb_array" or "human"). Unknown or invalid values raise ``ConfigError``.

    ## Version History
    - v0: first version.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array", "human"], "render_fps": 4}

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        if "robot_num" in kwargs:
            raise TypeError("robot_num is not a setting of the single-robot env; use crowdnav_env.parallel_env")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.config = CrowdNavConfig.from_kwargs(**kwargs)
        self.render_mode = render_mode
        self.sim = CrowdSim(self.config)
        cfg = self.config
        self.metadata = {**self.metadata, "render_fps": round(1.0 / cfg.time_step)}
        self.action_table = action_table(cfg.kinematics, cfg.robot_v_pref)
        self.action_space = make_action_space(cfg)
        self._check_action = ActionCheck(self.action_space, self.action_table, cfg.kinematics, cfg.robot_v_pref)
        self._slots = observation_slots(cfg.human_num, 1)
        self._dtype = observation_dtype(cfg)
        self.observation_space = observation_space(cfg, self._slots, self.sim.obstacle_slots)
        self._obstacle_obs: dict[str, np.ndarray] = {}
        self._renderer = None
        self._done = True

    # ------------------------------------------------------------------ API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        scenario = reset_options(options)
        super().reset(seed=seed)
        self.sim.reset(self.np_random, scenario)
        if self.sim.obstacle_slots:
            self._obstacle_obs = obstacle_arrays(self.sim.obstacle_edges, self.sim.obstacle_slots, self._dtype)
        self._done = False
        info = {"time": 0.0, "step": 0}
        if self.render_mode == "human":
            self.render()
        return self._obs(), info

    def step(self, action: Any):
        if self._done:
            raise RuntimeError("the episode has ended; call reset() before step()")
        r = self.sim.step_rows([self._check_action(action)])
        terminated = r.terminated[0]
        truncated = r.truncated and not terminated
        self._done = terminated or truncated
        info = r.info(0)
        if self.render_mode == "human":
            self.render()
        return self._obs(), r.reward[0], terminated, truncated, info

    def _obs(self) -> dict[str, np.ndarray]:
        obs = self.sim.observation(0, self._slots, self._dtype)
        for key, value in self._obstacle_obs.items():
            obs[key] = value.copy()
        return obs

    @property
    def gamma_step(self) -> float:
        """Per-step discount gamma ** (dt * v_pref) (0.974004 in the benchmark)."""
        return self.config.gamma_step
