"""reset(options=...) accepts only known keys, in the Gymnasium and the PettingZoo env."""

from __future__ import annotations

import pytest

import crowdnav_env
from crowdnav_env.gym_env import CrowdNavEnv


@pytest.fixture(params=["gym", "pettingzoo"])
def env(request):
    return CrowdNavEnv() if request.param == "gym" else crowdnav_env.parallel_env(robot_num=2)


def test_unknown_option_key_raises_naming_the_key_and_the_valid_keys(env):
    with pytest.raises(ValueError, match=r"unknown reset option\(s\) \['scenraio'\]; valid keys are \['scenario'\]"):
        env.reset(seed=0, options={"scenraio": None})


def test_non_dict_options_raise(env):
    with pytest.raises(ValueError, match=r"options must be a dict \(or None\), got list"):
        env.reset(seed=0, options=["scenario"])


def test_scenario_option_of_the_wrong_type_raises(env):
    with pytest.raises(ValueError, match=r"options\['scenario'\] must be a crowdnav_env.Scenario"):
        env.reset(seed=0, options={"scenario": {"robots": []}})


def test_none_and_empty_options_reset_the_same_episode(env):
    a, _ = env.reset(seed=3, options=None)
    b, _ = env.reset(seed=3, options={})
    flat = (lambda o: o) if isinstance(env, CrowdNavEnv) else (lambda o: o["robot_0"])
    assert all((flat(a)[k] == flat(b)[k]).all() for k in flat(a))
