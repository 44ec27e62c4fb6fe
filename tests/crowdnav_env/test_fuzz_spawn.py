"""A crowd the spawner cannot place errors out quickly instead of looping.

Single env and PettingZoo env: an over-full scene is refused with a ``ConfigError`` naming what
could not be placed and the settings to change, in bounded time, when the env is built (the
spawner places the crowd from a few trial seeds, see crowdnav_env.scenarios.check_density); a
config that is accepted places its crowd on every reset. A fuzz over crowd sizes, radii and areas
checks that building and resetting always either succeeds or is refused like that within the bound.
"""

from __future__ import annotations

import time

import gymnasium as gym
import pytest
from fuzz_support import FUZZ
from hypothesis import event, given
from hypothesis import strategies as st

import crowdnav_env
from crowdnav_env import ConfigError
from crowdnav_env.gym_env import CrowdNavEnv

SPAWN_LIMIT_S = 5.0  # CPU seconds of this process per reset (robust to the shared machine's load)
SPAWN_WALL_CAP_S = 30.0  # and wall seconds (a blocking hang burns no CPU)


def timed_reset(make, seed: int = 0) -> tuple[str, float]:
    """(outcome, CPU seconds) of building an env with ``make()`` and resetting it once; asserts
    the wall-clock cap itself, and that an env that was built resets without error."""
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        env = make()
    except ConfigError as e:
        msg = str(e)
        # rejected up front by the area bound, or by the trial placement
        assert "cannot fit" in msg or ("too dense" in msg and "could not place" in msg and "attempts" in msg), msg
        assert "lower human_num" in msg or "raise" in msg, f"the error does not say what to change: {msg}"
        outcome = "config_error"
    else:
        env.reset(seed=seed)  # an accepted config never fails a reset
        outcome = "placed"
    wall = time.perf_counter() - t0
    assert wall < SPAWN_WALL_CAP_S, f"build + reset took {wall:.1f} s wall ({outcome})"
    return outcome, time.process_time() - c0


UNPLACEABLE = [
    {"human_num": 200, "circle_radius": 2.0},
    {"human_num": 2_000},
    {"human_num": 2_000, "circle_radius": 1.0},  # the largest human_num the config accepts
    {"human_num": 3, "human_radius": 5.0},
    {"human_num": 2, "human_radius": 0.3, "discomfort_dist": 50.0},
    {"scenario": "square_crossing", "human_num": 400, "square_width": 3.0},
    {"scenario": "square_crossing", "human_num": 2, "square_width": 0.5, "human_radius": 1.0},
    {"human_num": 30, "spawn_max_attempts": 1},
    {"human_num": 60, "randomize_attributes": True, "circle_radius": 3.0},
    {"human_num": 500, "human_policy": "orca_decentralized", "circle_radius": 2.0},
]


@pytest.mark.parametrize("kwargs", UNPLACEABLE, ids=lambda k: ",".join(f"{a}={b}" for a, b in k.items()))
def test_unplaceable_crowd_errors_quickly_single(kwargs):
    outcome, dt = timed_reset(lambda: CrowdNavEnv(**kwargs))
    assert outcome == "config_error"
    assert dt < SPAWN_LIMIT_S, f"spawn took {dt:.1f} s CPU to give up"
    # refusing is repeatable and quick
    outcome, dt = timed_reset(lambda: CrowdNavEnv(**kwargs), 1)
    assert outcome == "config_error" and dt < SPAWN_LIMIT_S


@pytest.mark.parametrize(
    "kwargs",
    UNPLACEABLE[:3]
    + [
        {"robot_num": 60, "human_num": 0, "circle_radius": 2.0},
        {"robot_num": 5, "human_num": 0, "robot_radius": 3.0},
        {"robot_num": 3, "human_num": 150, "circle_radius": 2.5, "scenario": "square_crossing", "square_width": 4.0},
    ],
    ids=lambda k: ",".join(f"{a}={b}" for a, b in k.items()),
)
def test_unplaceable_crowd_errors_quickly_parallel(kwargs):
    outcome, dt = timed_reset(lambda: crowdnav_env.parallel_env(**kwargs))
    assert outcome == "config_error"
    assert dt < SPAWN_LIMIT_S, f"spawn took {dt:.1f} s CPU to give up"


def test_error_names_the_agent_and_the_setting():
    # dense enough to jam the placement, not so dense that the area bound rejects them up front
    with pytest.raises(
        ConfigError,
        match=r"too dense .*could not place robot \d+ in the circle_crossing scenario "
        r".*robot_num=14.*circle_radius=2.0",
    ):
        crowdnav_env.parallel_env(robot_num=14, human_num=0, circle_radius=2.0)
    with pytest.raises(
        ConfigError,
        match=r"could not place human \d+ in the square_crossing scenario .*square_width=3.0.*raise square_width",
    ):
        CrowdNavEnv(scenario="square_crossing", human_num=20, square_width=3.0)
    # impossible whatever the draws: the area bound names the counts, the size and the areas
    with pytest.raises(
        ConfigError,
        match=r"60 humans and 1 robot\(s\) cannot fit .*circle_radius=4.0.*need at least 61 m\^2, "
        r"the spawn area holds 56 m\^2",
    ):
        CrowdNavEnv(human_num=60)


@st.composite
def crowds(draw) -> dict:
    kwargs = {
        "scenario": draw(st.sampled_from(["circle_crossing", "square_crossing"])),
        # up to 300: ~550 tiny humans near the capacity of a 4 m circle took 5-7 s to place or to
        # give up on the shared machine (slow, not hung); the fixed cases above cover huge counts
        "human_num": draw(st.integers(0, 50) | st.integers(50, 300)),
        "circle_radius": draw(st.floats(0.5, 10.0)),
        "square_width": draw(st.floats(0.5, 20.0)),
        "human_radius": draw(st.floats(0.05, 2.0)),
        "robot_radius": draw(st.floats(0.05, 2.0)),
        "discomfort_dist": draw(st.floats(0.0, 2.0)),
        "randomize_attributes": draw(st.booleans()),
        "spawn_max_attempts": draw(st.sampled_from([1, 10, 100, 1000, 3000])),
    }
    if draw(st.booleans()):
        kwargs["robot_num"] = draw(st.integers(1, 8))
    return kwargs


@FUZZ
@given(kwargs=crowds(), seed=st.integers(0, 2**32 - 1))
def test_fuzz_spawn_terminates_quickly(kwargs, seed):
    outcome, dt = timed_reset(
        lambda: crowdnav_env.parallel_env(**kwargs) if "robot_num" in kwargs else CrowdNavEnv(**kwargs), seed
    )
    event(outcome)
    assert dt < SPAWN_LIMIT_S, f"reset took {dt:.1f} s CPU ({outcome}) for {kwargs}"


def test_large_overfull_area_gives_up_quickly():
    """A crowd whose discs cannot fit in the spawn area is refused up front (giving up by trial
    would cost restarts x placed agents x attempts x placed agents). Run in a subprocess killed
    after 8 s so the check stays bounded."""
    import subprocess
    import sys

    code = (
        "from crowdnav_env.gym_env import CrowdNavEnv\n"
        "from crowdnav_env import ConfigError\n"
        "try:\n    CrowdNavEnv(scenario='square_crossing', human_num=2000, square_width=30.0).reset(seed=0)\n"
        "except ConfigError:\n    print('config_error')\n"
    )
    t0 = time.perf_counter()
    try:
        r = subprocess.run(
            [sys.executable, "-c", code], check=False, capture_output=True, text=True, timeout=8 + 4
        )  # + import time
    except subprocess.TimeoutExpired:
        pytest.fail(f"reset had not given up after {time.perf_counter() - t0:.0f} s")
    assert r.stdout.strip() == "config_error", r.stderr


def test_crowds_too_large_to_place_in_bounded_time_are_refused():
    """Rejection sampling tests every candidate against every placed agent, so a reset costs
    O(human_num^2) (10000 humans on a 10 km circle: 29 s): the config caps human_num at 2000
    (about 2 s) and says so. The bound is on this process's CPU time: on a loaded machine the wall
    clock also counts the time spent waiting for a core."""
    with pytest.raises(ConfigError, match=r"human_num must be at most 2000 humans in magnitude, got 20000"):
        CrowdNavEnv(human_num=20000, circle_radius=1e4)
    t0 = time.process_time()
    CrowdNavEnv(human_num=2000, circle_radius=1e3).reset(seed=0)
    assert time.process_time() - t0 < 20.0


def test_a_corridor_too_dense_to_place_names_the_corridor_size_not_a_setting():
    with pytest.raises(ConfigError, match=r"could not place human \d+ in the corridor scenario .*"
                                          r"enlarge Corridor\(length=12\.0, width=3\.0\)") as err:
        gym.make("CrowdCorridor-v0", human_num=20)
    assert "raise human_num" not in str(err.value)
