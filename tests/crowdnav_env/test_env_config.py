"""Bad input raises clear errors naming the value and what is valid; nothing hangs."""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np
import pytest

import crowdnav_env
from crowdnav_env import ConfigError, CrowdNavConfig


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"humn_num": 5}, r"unknown setting\(s\) \['humn_num'\]; valid settings are \[.*'human_num'"),
        ({"human_radius": -0.3}, r"human_radius must be a finite number > 0, got -0.3"),
        ({"robot_radius": 0.0}, r"robot_radius must be a finite number > 0, got 0.0"),
        ({"human_v_pref": -1.0}, r"human_v_pref must be a finite number > 0"),
        ({"robot_v_pref": float("nan")}, r"robot_v_pref must be a finite number > 0, got nan"),
        ({"time_step": 0.0}, r"time_step must be a finite number > 0, got 0.0"),
        ({"time_step": -0.25}, r"time_step must be a finite number > 0"),
        ({"time_limit": 0.1}, r"time_limit must be at least time_step"),
        ({"human_num": -1}, r"human_num must be an integer >= 0, got -1"),
        ({"human_num": 2.5}, r"human_num must be an integer >= 0, got 2.5"),
        ({"kinematics": "diff_drive"}, r"kinematics must be one of \['holonomic', 'unicycle'\], got 'diff_drive'"),
        ({"human_policy": "sfm"}, r"human_policy must be one of \['orca', 'orca_decentralized'\]"),
        ({"action_type": "box"}, r"action_type must be one of \['discrete', 'continuous'\]"),
        ({"scenario": "spiral"}, r"scenario must be one of"),
        ({"robot_visible": "yes"}, r"robot_visible must be True or False, got 'yes'"),
        ({"circle_radius": -4.0}, r"circle_radius must be a finite number > 0"),
        ({"discomfort_dist": -0.1}, r"discomfort_dist must be a finite number >= 0"),
        ({"gamma": 1.5}, r"gamma must be a number in \(0, 1\], got 1.5"),
        ({"orca": {"time_horizon": 0}}, r"orca.time_horizon must be a finite number > 0"),
        ({"orca": {"horizon": 5}}, r"unknown orca setting\(s\) \['horizon'\]"),
    ],
)
def test_bad_settings_raise(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        gym.make("CrowdCircle-v0", **kwargs)


def test_dense_but_not_impossible_crowd_is_refused_at_construction_by_the_trial_placement():
    # 40 humans on a 4 m circle pass the area bound but jam: refused when the env is built.
    t0 = time.perf_counter()
    with pytest.raises(
        ConfigError, match=r"human_num=40 .*too dense .*at most 24 in 8 trials.*could not place human \d+"
    ):
        gym.make("CrowdCircle-v0", human_num=40)
    assert time.perf_counter() - t0 < 5.0


def test_robot_num_belongs_to_the_parallel_env():
    with pytest.raises(TypeError, match="parallel_env"):
        gym.make("CrowdCircle-v0", robot_num=2)


@pytest.mark.parametrize(
    "kwargs",
    [{"human_num": 200, "circle_radius": 2.0}, {"scenario": "square_crossing", "human_num": 400, "square_width": 3.0}],
)
def test_unplaceable_crowd_errors_quickly(kwargs):
    t0 = time.perf_counter()
    with pytest.raises(
        ConfigError, match=r"(could not place human \d+ .* after 1000 attempts|cannot fit) .* lower human_num"
    ):
        gym.make("CrowdCircle-v0", **kwargs)
    assert time.perf_counter() - t0 < 10.0


@pytest.mark.parametrize(
    "action, match",
    [
        (81, r"integer in \[0, 81\), got 81"),
        (-1, r"integer in \[0, 81\), got -1"),
        (2.5, r"integer in \[0, 81\)"),
        (np.array([1, 2]), r"integer in \[0, 81\)"),
        ("up", r"integer in \[0, 81\)"),
        (float("nan"), r"integer in \[0, 81\)"),
    ],
)
def test_bad_discrete_actions_raise(action, match):
    env = gym.make("CrowdCircle-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(action)


@pytest.mark.parametrize(
    "action, match",
    [
        (np.array([np.nan, 0.0]), r"action must be finite, got \[nan, 0.0\]"),
        (np.array([1.5, 0.0]), r"outside the action space"),
        (np.array([0.0, -2.0]), r"outside the action space"),
        (np.array([0.0, 0.0, 0.0]), r"shape \(2,\), got shape \(3,\)"),
        (3, r"shape \(2,\), got shape \(\)"),
    ],
)
def test_bad_continuous_actions_raise(action, match):
    env = gym.make("CrowdCircle-v0", action_type="continuous")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(action)
    obs, *_ = env.step(np.zeros(2, np.float32))  # the env is still usable
    assert all(np.all(np.isfinite(v)) for v in obs.values())


def test_numpy_integer_actions_are_accepted():
    env = gym.make("CrowdCircle-v0")
    env.reset(seed=0)
    env.step(np.int64(3))
    env.step(np.array([4]))


def test_config_round_trip_and_replace():
    cfg = CrowdNavConfig(human_num=7, orca=crowdnav_env.ORCAParams(time_horizon=3.0))
    assert CrowdNavConfig.from_kwargs(**cfg.to_dict()) == cfg
    assert cfg.replace(human_num=3).human_num == 3
    with pytest.raises(ConfigError):
        cfg.replace(human_num=-3)


def test_benchmark_seed_splits():
    test, val = crowdnav_env.benchmark_seeds("test"), crowdnav_env.benchmark_seeds("val")
    assert len(test) == 500 and len(val) == 100 and len(set(test)) == 500
    assert not set(test) & set(val)
    lo, hi = crowdnav_env.TRAIN_SEED_RANGE
    assert all(not lo <= s < hi for s in test + val)
    with pytest.raises(ValueError, match=r"split must be one of \['test', 'val'\], got 'train'"):
        crowdnav_env.benchmark_seeds("train")
