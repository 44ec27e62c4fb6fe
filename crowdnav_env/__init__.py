"""crowdnav_env: Gymnasium and PettingZoo crowd-navigation environments over one simulator core.

``import crowdnav_env`` registers ``CrowdCircle-v0`` (the MP-RGL paper's benchmark),
``CrowdSquare-v0`` and the worlds with static obstacles ``CrowdCorridor-v0``, ``CrowdDoorway-v0``
and ``CrowdObstacles-v0`` (docs/worlds.md); ``gym.make("crowdnav_env:CrowdCircle-v0")`` works
without the import. The ids without static obstacles have :class:`crowdnav_env.batched.BatchedCrowdEnv`
as their ``vector_entry_point`` (``gym.make_vec(id, num_envs)``, Gymnasium's default mode for them).
"""

from __future__ import annotations

from .config import ConfigError, CrowdNavConfig, LegacySettings, ORCAParams, RewardConfig
from .generators import GENERATORS, CircleCrossing, Corridor, Doorway, ObstacleField, ScenarioGenerator, SquareCrossing
from .kinematics import N_ACTIONS, action_table
from .legacy import legacy_case, legacy_cases, legacy_resets
from .parallel_env import env, parallel_env
from .reward import EVENTS, RewardFunction
from .scenario import HumanSpec, RobotSpec, Scenario, ScenarioError
from .seeds import TRAIN_SEED_RANGE, benchmark_seeds

__all__ = [
    "ENV_IDS",
    "EVENTS",
    "GENERATORS",
    "N_ACTIONS",
    "TRAIN_SEED_RANGE",
    "CircleCrossing",
    "ConfigError",
    "Corridor",
    "CrowdNavConfig",
    "Doorway",
    "HumanSpec",
    "LegacySettings",
    "ORCAParams",
    "ObstacleField",
    "RewardConfig",
    "RewardFunction",
    "RobotSpec",
    "Scenario",
    "ScenarioError",
    "ScenarioGenerator",
    "SquareCrossing",
    "action_table",
    "benchmark_seeds",
    "env",
    "legacy_case",
    "legacy_cases",
    "legacy_resets",
    "parallel_env",
    "register_envs",
]

__version__ = "0.1.0"

#: Registered ids and the settings that distinguish them.
ENV_IDS = {
    "CrowdCircle-v0": {"scenario": "circle_crossing"},
    "CrowdSquare-v0": {"scenario": "square_crossing"},
    # the robot walks the corridor end to end, from (0, -5) to (0, 5): circle_radius is that half distance
    "CrowdCorridor-v0": {"scenario": "corridor", "circle_radius": 5.0},
    "CrowdDoorway-v0": {"scenario": "doorway"},
    "CrowdObstacles-v0": {"scenario": "obstacle_field"},
}


def register_envs() -> None:
    """Register the Gymnasium ids (idempotent: called on import)."""
    import gymnasium as gym

    for env_id, kwargs in ENV_IDS.items():
        if env_id not in gym.registry:
            # the batched env steps worlds without static obstacles (the generator's obstacle slots, the
            # test BatchedCrowdEnv makes); the obstacle worlds' make_vec default stays Gymnasium's "sync"
            batched = GENERATORS[kwargs["scenario"]].obstacle_slots(CrowdNavConfig.from_kwargs(**kwargs)) == 0
            gym.register(
                id=env_id, entry_point="crowdnav_env.gym_env:CrowdNavEnv", kwargs=dict(kwargs),
                vector_entry_point="crowdnav_env.batched:BatchedCrowdEnv" if batched else None,
            )


register_envs()
