"""Magnitude fuzzing: one setting at a time at an extreme magnitude (1e-12 .. 1e12,
either sign), the rest at their defaults. The contract of tests/crowdnav_env/test_fuzz_env_config.py holds at
every magnitude: a ``ConfigError`` naming the setting, or a full episode with finite
observations inside ``observation_space`` and finite rewards, in bounded time.

Crowd sizes are left to tests/test_fuzz_spawn.py (placement time grows with the crowd).
"""

from __future__ import annotations

import math

import pytest
from fuzz_support import FUZZ, run_gym_episode
from hypothesis import event, given
from hypothesis import strategies as st

from crowdnav_env import ConfigError
from crowdnav_env.gym_env import CrowdNavEnv

FLOAT_SETTINGS = [
    "time_step", "circle_radius", "square_width", "robot_radius", "robot_v_pref", "human_radius", "human_v_pref",
    "gamma", "success_reward", "collision_penalty", "discomfort_dist", "discomfort_penalty_factor",
]
ORCA_SETTINGS = ["neighbor_dist", "time_horizon", "time_horizon_obst", "radius_margin"]
INT_SETTINGS = ["spawn_max_attempts", "orca.max_neighbors"]


@st.composite
def extreme_value(draw):
    sign = draw(st.sampled_from([1.0, 1.0, -1.0]))
    return sign * 10.0 ** draw(st.floats(-12.0, 12.0))


@st.composite
def one_extreme_setting(draw) -> tuple[str, dict]:
    name = draw(st.sampled_from(FLOAT_SETTINGS + ["orca." + k for k in ORCA_SETTINGS] + INT_SETTINGS))
    if name in INT_SETTINGS:
        value = draw(
            st.integers(-10, 10) | st.integers(10**6, 10**12).map(lambda v: v * draw(st.sampled_from([1, -1])))
        )
    else:
        value = draw(extreme_value())
    kwargs: dict = {
        "human_num": draw(st.integers(0, 6)),
        "scenario": draw(st.sampled_from(["circle_crossing", "square_crossing"])),
    }
    if name.startswith("orca."):
        kwargs["orca"] = {name[5:]: value}
    else:
        kwargs[name] = value
    # keep every episode short: at most 200 steps of whatever time step
    step = kwargs.get("time_step", 0.25)
    if isinstance(step, float) and math.isfinite(step) and step > 0:
        kwargs["time_limit"] = step * draw(st.floats(1.0, 200.0))
    return name, kwargs


@FUZZ
@given(setup=one_extreme_setting(), seed=st.integers(0, 2**32 - 1))
def test_fuzz_one_extreme_magnitude(setup, seed):
    name, kwargs = setup
    try:
        CrowdNavEnv(**kwargs)
    except ConfigError as e:
        short = name.split(".")[-1]
        assert short in str(e) or "time_limit" in str(e), f"the ConfigError for {name} does not name it: {e}"
        event("config_error")
        return
    event(run_gym_episode(kwargs, seed))


@pytest.mark.parametrize("name", FLOAT_SETTINGS)
@pytest.mark.parametrize("value", [1e12, 1e300, -1e300])
def test_huge_magnitudes_are_config_errors_or_run(name, value):
    kwargs = {name: value, "time_limit": (value if name == "time_step" else 0.25) * 100}
    try:
        CrowdNavEnv(**kwargs)
    except ConfigError:
        return
    assert run_gym_episode(kwargs, 0) != "config_error"
