"""Configuration fuzzing of the Gymnasium env.

Contract: every draw of settings either builds an env that runs one full episode (reset, then
random actions until terminated or truncated, never past ``max_steps``) with finite
observations inside ``observation_space`` and finite rewards, or raises
``crowdnav_env.ConfigError`` (at construction or on reset: a crowd the spawner cannot place),
all within a bounded wall time per example.

The main fuzz test draws from wide but physical ranges mixed with invalid values (negative,
zero, NaN, inf, bool, string, None, NumPy scalars, wrong types). Regression tests below
pin down draws at the edges of the contract (extreme magnitudes, large ORCA radius margins,
nonstop respawns).

``FUZZ_EXAMPLES`` (environment variable) raises the example count for a longer local run.
"""

from __future__ import annotations

import pytest
from fuzz_support import FUZZ, env_settings, run_gym_episode
from hypothesis import event, given
from hypothesis import strategies as st

from crowdnav_env import ConfigError
from crowdnav_env.gym_env import CrowdNavEnv
from crowdnav_env.reward import EVENTS


@FUZZ
@given(kwargs=env_settings(), seed=st.integers(0, 2**32 - 1))
def test_fuzz_gym_env_settings(kwargs, seed):
    event(run_gym_episode(kwargs, seed))


def test_fuzz_covers_both_outcomes():
    """Sanity of the harness itself: the default env runs, a bad value is a ConfigError."""
    assert run_gym_episode({}, 0) in EVENTS
    assert run_gym_episode({"human_radius": float("nan")}, 0) == "config_error"
    # too dense to place: refused when the env is built (an accepted config never fails a reset)
    assert run_gym_episode({"human_num": 300, "circle_radius": 1.0}, 0) == "config_error"


def test_step_count_limit_is_enforced():
    """A time limit of more than 1e6 steps is refused up front instead of an endless episode."""
    with pytest.raises(ConfigError, match="at most 1e6 steps"):
        CrowdNavEnv(time_step=1e-6, time_limit=10.0)


# ---------------------------------------------------------------------- extreme magnitudes
# Each of these draws would overflow to inf/NaN in the simulation: the config bounds every
# magnitude (crowdnav_env.config._LIMITS) and names the setting.
EXTREME = [
    pytest.param({"circle_radius": 1e300}, "circle_radius", id="circle_radius=1e300"),
    pytest.param({"scenario": "square_crossing", "square_width": 1e300}, "square_width", id="square_width=1e300"),
    pytest.param({"human_v_pref": 1e300}, "human_v_pref", id="human_v_pref=1e300"),
    pytest.param({"time_step": 1e296, "time_limit": 1e300}, "time_", id="time_step=1e296"),
    pytest.param({"orca": {"radius_margin": 1e300}}, "orca.radius_margin", id="radius_margin=1e300"),
    pytest.param(
        {"discomfort_dist": 1.0, "discomfort_penalty_factor": 1e307, "time_step": 100.0, "time_limit": 1000.0,
         "human_num": 2, "circle_radius": 10.0},
        "discomfort_penalty_factor",
        id="discomfort_penalty_factor*time_step overflows (NaN reward)",
    ),
]


@pytest.mark.parametrize("kwargs, name", EXTREME)
def test_extreme_magnitudes_are_config_errors(kwargs, name):
    with pytest.raises(ConfigError, match=rf"{name}\S* must be at most .* in magnitude"):
        CrowdNavEnv(**kwargs)


def test_orca_margin_keeps_humans_within_v_pref():
    """orca.radius_margin = 1 m makes RVO2 return human speeds up to 12% above v_pref (its discs
    overlap); the env caps them, so the observations stay inside the observation space."""
    for seed in range(30):
        run_gym_episode({"orca": {"radius_margin": 1.0}, "human_num": 10}, seed)


def test_nonstop_respawn_never_aborts_an_episode():
    """20 nonstop humans on the default 4 m circle: reset places them all, and a human reaching
    its goal that cannot be re-placed must not abort the episode (an unattended training run would
    die hours in): the simulator retries the respawn on the next step."""
    for seed in range(20):
        run_gym_episode({"human_num": 20, "nonstop_human": True, "time_limit": 60.0}, seed)
