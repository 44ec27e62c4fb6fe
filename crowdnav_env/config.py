"""Typed, validated settings of the crowd simulator.

One frozen dataclass, :class:`CrowdNavConfig`, holds every setting of an environment. It is
built once at construction (``gym.make(id, **kwargs)`` passes its keyword arguments here) and
never changed afterwards. Field names follow the original CrowdNav configuration where one
exists, so settings carry over. Derived values are properties, never stored copies.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

__all__ = [
    "ACTION_TYPES",
    "HUMAN_POLICIES",
    "KINEMATICS",
    "SCENARIOS",
    "ConfigError",
    "CrowdNavConfig",
    "LegacySettings",
    "ORCAParams",
    "RewardConfig",
]

SCENARIOS = ("circle_crossing", "square_crossing", "corridor", "doorway", "obstacle_field")
KINEMATICS = ("holonomic", "unicycle")
HUMAN_POLICIES = ("orca", "orca_decentralized")
ACTION_TYPES = ("discrete", "continuous")


class ConfigError(ValueError):
    """A setting has a value the simulator cannot use; the message names it and what is valid."""


def _check_positive(name: str, value: float) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ConfigError(f"{name} must be a finite number > 0, got {value!r}")


def _check_non_negative(name: str, value: float) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
        raise ConfigError(f"{name} must be a finite number >= 0, got {value!r}")


def _check_finite(name: str, value: float) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{name} must be a finite number, got {value!r}")


def _check_int(name: str, value: int, minimum: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ConfigError(f"{name} must be an integer >= {minimum}, got {value!r}")


def _check_at_most(name: str, value: float, limit: float, unit: str) -> None:
    """Magnitudes beyond physical sense would overflow float32 observations or float64 rewards."""
    if abs(value) > limit:
        raise ConfigError(f"{name} must be at most {limit:g} {unit} in magnitude, got {value!r}")


def _check_bool(name: str, value: bool) -> None:
    if not isinstance(value, bool):
        raise ConfigError(f"{name} must be True or False, got {value!r}")


def _check_choice(name: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ConfigError(f"{name} must be one of {list(choices)}, got {value!r}")


#: Largest magnitudes accepted, far beyond any crowd but far inside float32 / float64 range, so
#: that positions, speeds and rewards stay finite (dict: name -> (limit, unit)).
_LIMITS = {
    # Placement tests each candidate against every placed agent (quadratic): 2000 humans reset
    # in about 2 s on the 2-core reference machine; larger crowds are outside this simulator's design.
    "human_num": (2_000, "humans"),
    "robot_num": (100, "robots"),
    "time_step": (1e3, "s"),
    "time_limit": (1e7, "s"),
    "circle_radius": (1e4, "m"),
    "square_width": (1e4, "m"),
    "robot_radius": (1e3, "m"),
    "human_radius": (1e3, "m"),
    "robot_v_pref": (1e3, "m/s"),
    "human_v_pref": (1e3, "m/s"),
    "spawn_max_attempts": (10_000_000, "candidates"),
}
_REWARD_LIMITS = {
    "success_reward": 1e6,
    "collision_penalty": 1e6,
    "discomfort_dist": 1e3,
    "discomfort_penalty_factor": 1e6,
}


@dataclass(frozen=True)
class RewardConfig:
    """The reward's named terms (docs/env.md, "Rewards").

    success_reward: reward when the robot reaches its goal.
    collision_penalty: reward when the robot collides (negative).
    discomfort_dist: d_min threshold in metres below which the discomfort term applies.
    discomfort_penalty_factor: the discomfort term is (d_min - discomfort_dist) * factor * dt.
    """

    success_reward: float = 1.0
    collision_penalty: float = -0.25
    discomfort_dist: float = 0.2
    discomfort_penalty_factor: float = 0.5

    def __post_init__(self) -> None:
        _check_finite("success_reward", self.success_reward)
        _check_finite("collision_penalty", self.collision_penalty)
        _check_non_negative("discomfort_dist", self.discomfort_dist)
        _check_non_negative("discomfort_penalty_factor", self.discomfort_penalty_factor)
        for name, unit in (("success_reward", ""), ("collision_penalty", ""), ("discomfort_dist", "m"),
                           ("discomfort_penalty_factor", "per m per s")):
            _check_at_most(name, getattr(self, name), _REWARD_LIMITS[name], unit)


@dataclass(frozen=True)
class ORCAParams:
    """Parameters of the ORCA humans (docs/env.md, "ORCA humans"). Distances in m, times in s."""

    neighbor_dist: float = 10.0
    max_neighbors: int = 10
    time_horizon: float = 5.0
    time_horizon_obst: float = 5.0
    radius_margin: float = 0.01  # added to every radius inside the RVO2 simulation

    def __post_init__(self) -> None:
        _check_positive("orca.neighbor_dist", self.neighbor_dist)
        _check_int("orca.max_neighbors", self.max_neighbors, 1)
        _check_positive("orca.time_horizon", self.time_horizon)
        _check_positive("orca.time_horizon_obst", self.time_horizon_obst)
        _check_non_negative("orca.radius_margin", self.radius_margin)
        _check_at_most("orca.neighbor_dist", self.neighbor_dist, 1e4, "m")
        _check_at_most("orca.max_neighbors", self.max_neighbors, 10_000, "agents")
        _check_at_most("orca.time_horizon", self.time_horizon, 1e4, "s")
        _check_at_most("orca.time_horizon_obst", self.time_horizon_obst, 1e4, "s")
        _check_at_most("orca.radius_margin", self.radius_margin, 1e3, "m")


@dataclass(frozen=True)
class LegacySettings:
    """Switches that reproduce the original CrowdNav / RGL code's deviations (all off by default).

    previous_velocity_collision: test a robot-human collision with the human's velocity of the
        previous step instead of the one it moves with during this step.
    early_time_limit: end the episode once the clock reaches ``time_limit - 1`` s (29 s, 117 steps
        in the benchmark), checking the timeout before collision and success on that step.
    uncapped_human_speed: keep the speeds RVO2 returns slightly above v_pref (single-precision
        rounding) instead of scaling them back.
    float64_observations: observations (and their spaces) in float64 instead of float32.

    ``legacy=True`` in ``from_kwargs`` turns all four on. See docs/worlds.md.
    """

    previous_velocity_collision: bool = False
    early_time_limit: bool = False
    uncapped_human_speed: bool = False
    float64_observations: bool = False

    def __post_init__(self) -> None:
        for f in fields(self):
            _check_bool(f"legacy.{f.name}", getattr(self, f.name))

    @classmethod
    def all_on(cls) -> LegacySettings:
        return cls(True, True, True, True)


@dataclass(frozen=True)
class CrowdNavConfig:
    """Every setting of a crowd-navigation environment. Defaults are the paper's benchmark.

    Units: metres, seconds, metres per second, radians.

    scenario: the scenario generator: a name, ``"circle_crossing"``, ``"square_crossing"``,
        ``"corridor"``, ``"doorway"`` or ``"obstacle_field"``, or a generator object with
        ``generate(rng, config)`` (see :mod:`crowdnav_env.generators` and docs/worlds.md).
    human_num: number of humans (0 is a valid empty crowd).
    robot_num: number of robots (1 for the Gymnasium env; the PettingZoo env sets K here).
    time_step: simulation step dt.
    time_limit: the episode is truncated when the clock reaches it.
    circle_radius: radius of the crossing circle; the robot starts at (0, -R) towards (0, R).
    square_width: width W of the square-crossing area.
    randomize_attributes: draw each human's v_pref ~ U(0.5, 1.5) and radius ~ U(0.3, 0.5).
    nonstop_human: re-spawn a human with a new start and goal once it reaches its goal.
    robot_visible: whether the humans see (and avoid) the robot; False is the paper's setting.
    kinematics: robot kinematics, ``"holonomic"`` or ``"unicycle"``.
    human_policy: ``"orca"`` (one shared simulation) or ``"orca_decentralized"``.
    action_type: ``"discrete"`` (the 81 actions) or ``"continuous"`` (a velocity box).
    robot_radius, robot_v_pref, human_radius, human_v_pref: agent sizes and preferred speeds.
    gamma: discount per second; the per-step discount is gamma ** (time_step * robot_v_pref).
    spawn_max_attempts: candidate positions tried per agent before the scene is drawn again (up
        to 200 times per reset; crowds too dense to place are refused at construction).
    legacy: :class:`LegacySettings`, the original code's deviations (off by default).
    """

    scenario: str = "circle_crossing"
    human_num: int = 5
    robot_num: int = 1
    time_step: float = 0.25
    time_limit: float = 30.0
    circle_radius: float = 4.0
    square_width: float = 20.0
    randomize_attributes: bool = False
    nonstop_human: bool = False
    robot_visible: bool = False
    kinematics: str = "holonomic"
    human_policy: str = "orca"
    action_type: str = "discrete"
    robot_radius: float = 0.3
    robot_v_pref: float = 1.0
    human_radius: float = 0.3
    human_v_pref: float = 1.0
    gamma: float = 0.9
    success_reward: float = 1.0
    collision_penalty: float = -0.25
    discomfort_dist: float = 0.2
    discomfort_penalty_factor: float = 0.5
    spawn_max_attempts: int = 1000
    orca: ORCAParams = field(default_factory=ORCAParams)
    legacy: LegacySettings = field(default_factory=LegacySettings)

    def __post_init__(self) -> None:
        if isinstance(self.scenario, str) or not callable(getattr(self.scenario, "generate", None)):
            _check_choice("scenario", self.scenario, SCENARIOS)
        if not isinstance(self.legacy, LegacySettings):
            raise ConfigError(
                f"legacy must be a LegacySettings (or True/False/a mapping in from_kwargs), got {self.legacy!r}"
            )
        _check_int("human_num", self.human_num, 0)
        _check_int("robot_num", self.robot_num, 1)
        _check_positive("time_step", self.time_step)
        _check_positive("time_limit", self.time_limit)
        if self.time_limit < self.time_step:
            raise ConfigError(
                f"time_limit must be at least time_step ({self.time_step}), got {self.time_limit!r}"
            )
        if self.time_limit / self.time_step > 1_000_000:
            raise ConfigError(
                f"time_limit / time_step must be at most 1e6 steps, got {self.time_limit!r} / {self.time_step!r}"
            )
        _check_positive("circle_radius", self.circle_radius)
        _check_positive("square_width", self.square_width)
        _check_bool("randomize_attributes", self.randomize_attributes)
        _check_bool("nonstop_human", self.nonstop_human)
        _check_bool("robot_visible", self.robot_visible)
        _check_choice("kinematics", self.kinematics, KINEMATICS)
        _check_choice("human_policy", self.human_policy, HUMAN_POLICIES)
        _check_choice("action_type", self.action_type, ACTION_TYPES)
        _check_positive("robot_radius", self.robot_radius)
        _check_positive("robot_v_pref", self.robot_v_pref)
        _check_positive("human_radius", self.human_radius)
        _check_positive("human_v_pref", self.human_v_pref)
        if isinstance(self.gamma, bool) or not isinstance(self.gamma, (int, float)) or not 0 < self.gamma <= 1:
            raise ConfigError(f"gamma must be a number in (0, 1], got {self.gamma!r}")
        _check_int("spawn_max_attempts", self.spawn_max_attempts, 1)
        if not isinstance(self.orca, ORCAParams):
            raise ConfigError(f"orca must be an ORCAParams, got {type(self.orca).__name__}")
        for name, (limit, unit) in _LIMITS.items():
            _check_at_most(name, getattr(self, name), limit, unit)
        # The reward terms are validated by building them once.
        self.reward  # noqa: B018 (the property validates)

    # ----------------------------------------------------------------- derived values
    @property
    def reward(self) -> RewardConfig:
        """The reward terms as one object: the env and the planner both read this."""
        return RewardConfig(
            success_reward=self.success_reward,
            collision_penalty=self.collision_penalty,
            discomfort_dist=self.discomfort_dist,
            discomfort_penalty_factor=self.discomfort_penalty_factor,
        )

    @property
    def max_steps(self) -> int:
        """Number of steps after which the episode is truncated (120 in the benchmark). With
        ``legacy.early_time_limit`` the originals' rule: the first step that starts with the clock
        at or past time_limit - 1 (117 in the benchmark, the step from 29 s to 29.25 s)."""
        if self.legacy.early_time_limit:
            return max(1, math.ceil((self.time_limit - 1.0) / self.time_step - 1e-9) + 1)
        return max(1, math.ceil(self.time_limit / self.time_step - 1e-9))

    @property
    def gamma_step(self) -> float:
        """Discount per step: gamma ** (time_step * robot_v_pref) = 0.974004 in the benchmark."""
        return self.gamma ** (self.time_step * self.robot_v_pref)

    @property
    def human_separation(self) -> float:
        """Extra clearance between spawned starts (and goals) beyond the two radii, in m."""
        return self.discomfort_dist

    # ----------------------------------------------------------------- construction
    @classmethod
    def from_kwargs(cls, **kwargs: Any) -> CrowdNavConfig:
        """Build from keyword arguments, rejecting unknown keys with the list of valid ones.

        ``orca`` may be an :class:`ORCAParams` or a mapping of its fields.
        """
        valid = [f.name for f in fields(cls)]
        unknown = sorted(set(kwargs) - set(valid))
        if unknown:
            raise ConfigError(f"unknown setting(s) {unknown}; valid settings are {valid}")
        orca = kwargs.get("orca")
        if isinstance(orca, Mapping):
            orca_valid = [f.name for f in fields(ORCAParams)]
            bad = sorted(set(orca) - set(orca_valid))
            if bad:
                raise ConfigError(f"unknown orca setting(s) {bad}; valid are {orca_valid}")
            kwargs = {**kwargs, "orca": ORCAParams(**orca)}
        legacy = kwargs.get("legacy")
        if isinstance(legacy, bool):
            kwargs = {**kwargs, "legacy": LegacySettings.all_on() if legacy else LegacySettings()}
        elif isinstance(legacy, Mapping):
            legacy_valid = [f.name for f in fields(LegacySettings)]
            bad = sorted(set(legacy) - set(legacy_valid))
            if bad:
                raise ConfigError(f"unknown legacy setting(s) {bad}; valid are {legacy_valid}")
            kwargs = {**kwargs, "legacy": LegacySettings(**legacy)}
        return cls(**kwargs)

    def replace(self, **changes: Any) -> CrowdNavConfig:
        """A copy with some settings changed (validated like a new config)."""
        return self.from_kwargs(**{**self.to_dict(), **changes})

    def to_dict(self) -> dict[str, Any]:
        """Plain dict of every setting (``orca`` and ``legacy`` as nested dicts); JSON-serialisable
        when ``scenario`` is a name (a generator object is kept as it is)."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["orca"] = dataclasses.asdict(self.orca)
        out["legacy"] = dataclasses.asdict(self.legacy)
        return out
