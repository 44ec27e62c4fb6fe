"""Every shipped checkpoint loads and acts in every registered world, at 0, 1, 10 and 20 humans."""

import gymnasium as gym
import numpy as np
import pytest

import crowdnav_env  # noqa: F401  (registers the envs)
from crowdnav_env import ENV_IDS
from crowdnav_env.generators import Corridor
from rgl_agent.pretrained import VARIANT_ENV, available_variants, load_pretrained

SHIPPED = [(name, seed, variant) for variant, by_name in available_variants().items()
           for name, seeds in by_name.items() for seed in seeds]
#: the lowest shipped seed of every (method, variant): the architectures; the other seeds differ in weights only
ARCHITECTURES = sorted({(n, v): s for n, s, v in sorted(SHIPPED, reverse=True)}.items())
HUMAN_NUMS = (0, 1, 10, 20)
#: the two worlds whose default size holds fewer than 20 humans, enlarged for that count
ROOM_FOR_20 = {"CrowdCorridor-v0": {"scenario": Corridor(length=20.0, width=4.0)},
               "CrowdDoorway-v0": {"circle_radius": 6.0}}


def _acts(policy, env, steps: int) -> None:
    obs, _ = env.reset(seed=1000)
    for _ in range(steps):
        action, _ = policy.predict(obs, deterministic=True)
        assert env.action_space.contains(action.item() if np.ndim(action) == 0 else action), action
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            break


def _env(env_id: str, variant: str, human_num: int | None = None):
    settings = {} if human_num is None else {"human_num": human_num}
    if human_num is not None and human_num >= 20:
        settings.update(ROOM_FOR_20.get(env_id, {}))
    return gym.make(env_id, **settings, **VARIANT_ENV[variant])


def test_every_learned_method_is_shipped():
    assert {name for name, _, _ in SHIPPED} >= {"lm-sarl-linear", "rgl-linear", "mp-rgl-onestep", "mp-rgl-multistep",
                                                "mp-rgl-rc", "ppo-rgl"}


@pytest.mark.parametrize("name, seed, variant", SHIPPED, ids=[f"{n}-{v}-seed{s}" for n, s, v in SHIPPED])
def test_every_shipped_checkpoint_acts_in_every_registered_world(name, seed, variant):
    for env_id in sorted(ENV_IDS):
        env = _env(env_id, variant)
        _acts(load_pretrained(name, seed=seed, variant=variant, observation_space=env.observation_space), env, steps=1)


@pytest.mark.parametrize("name_variant, seed", ARCHITECTURES, ids=[f"{n}-{v}" for (n, v), _ in ARCHITECTURES])
@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_every_shipped_architecture_acts_at_0_1_10_and_20_humans(name_variant, seed, env_id):
    name, variant = name_variant
    for human_num in HUMAN_NUMS:
        env = _env(env_id, variant, human_num)
        assert env.unwrapped.config.human_num == human_num
        _acts(load_pretrained(name, seed=seed, variant=variant, observation_space=env.observation_space), env, steps=2)
