"""The originals' test cases and the legacy settings."""

from __future__ import annotations

import math

import numpy as np
import pytest

import crowdnav_env
from crowdnav_env import CrowdNavConfig
from crowdnav_env.gym_env import CrowdNavEnv


def test_legacy_case_0_has_the_humans_computed_by_hand_from_the_legacy_stream():
    # Re-derive test case 0 from RandomState(1000) draws directly: per human, tries of three draws
    # (angle = U * pi * 2, x noise, y noise); reject p within 0.3 + 0.3 + 0.2 = 0.8 m of any placed
    # start or goal (robot (0, -4) -> (0, 4) first).
    u = np.random.RandomState(1000).random_sample(3 * 200)
    placed = [((0.0, -4.0), (0.0, 4.0))]
    k = 0
    expected = []
    while len(expected) < 5:
        angle, nx, ny = u[k] * np.pi * 2, u[k + 1] - 0.5, u[k + 2] - 0.5
        k += 3
        p = (4.0 * np.cos(angle) + nx, 4.0 * np.sin(angle) + ny)
        if all(math.dist(p, s) >= 0.8 and math.dist(p, g) >= 0.8 for s, g in placed):
            expected.append(p)
            placed.append((p, (-p[0], -p[1])))
    case = crowdnav_env.legacy_case(0)
    assert [h.start for h in case.humans] == [(float(x), float(y)) for x, y in expected]
    assert [h.goal for h in case.humans] == [(-float(x), -float(y)) for x, y in expected]
    assert case.robots[0].start == (0.0, -4.0) and case.robots[0].theta == math.pi / 2
    assert all(h.radius == 0.3 and h.v_pref == 1.0 for h in case.humans)


def test_legacy_cases_never_touch_the_global_numpy_generator_and_have_the_split_sizes():
    np.random.seed(123)
    before = np.random.get_state()[1].copy()
    test, val = crowdnav_env.legacy_cases("test"), crowdnav_env.legacy_cases("val")
    np.testing.assert_array_equal(np.random.get_state()[1], before)
    assert len(test) == 500 and len(val) == 100
    assert crowdnav_env.legacy_case(3, "val") == val[3] and crowdnav_env.legacy_case(499) == test[499]
    with pytest.raises(ValueError, match="split must be one of"):
        crowdnav_env.legacy_cases("train")


def test_legacy_square_and_randomized_cases_draw_attributes_first_and_keep_separation():
    cfg = CrowdNavConfig(scenario="square_crossing", randomize_attributes=True, human_num=10)
    case = crowdnav_env.legacy_case(7, config=cfg)
    rs = np.random.RandomState(1007)
    v_pref, radius = rs.uniform(0.5, 1.5), rs.uniform(0.3, 0.5)
    assert (case.humans[0].v_pref, case.humans[0].radius) == (v_pref, radius)
    starts = [(0.0, -4.0)] + [h.start for h in case.humans]
    radii = [0.3] + [h.radius for h in case.humans]
    for i in range(1, len(starts)):
        for j in range(i):
            assert math.dist(starts[i], starts[j]) >= radii[i] + radii[j] + 0.2


def test_legacy_resets_run_each_case_exactly():
    env = CrowdNavEnv()
    kw = next(iter(crowdnav_env.legacy_resets("val")))
    obs, _ = env.reset(**kw)
    np.testing.assert_allclose(
        obs["humans"][:, :2], [h.start for h in crowdnav_env.legacy_case(0, "val").humans], atol=1e-6
    )


def test_legacy_time_limit_is_117_steps_with_timeout_before_success():
    assert CrowdNavConfig.from_kwargs(legacy=True).max_steps == 117 and CrowdNavConfig().max_steps == 120
    # the goal (29.4 m away at 1 m/s, radius 0.3) is first reached on step 117 (the robot ends at
    # y = 25.25): a timeout under the originals' rule, a success by default
    case = crowdnav_env.Scenario(robots=(crowdnav_env.RobotSpec((0.0, -4.0), (0.0, 25.4), math.pi / 2),))
    for legacy, event, reward in ((True, "timeout", 0.0), (False, "success", 1.0)):
        env = CrowdNavEnv(human_num=0, legacy=legacy, circle_radius=30.0, time_limit=40.0 if not legacy else 30.0)
        env.reset(options={"scenario": case})
        for _ in range(117):
            _, r, term, trunc, info = env.step(1 + 4 * 5 + 4)
            if term or trunc:
                break
        assert info["step"] == 117 and info["event"] == event and r == reward


def test_legacy_settings_are_one_group_off_by_default():
    assert CrowdNavConfig().legacy == crowdnav_env.LegacySettings()
    on = CrowdNavConfig.from_kwargs(legacy=True).legacy
    assert (
        on.previous_velocity_collision and on.early_time_limit and on.uncapped_human_speed and on.float64_observations
    )
    env = CrowdNavEnv(legacy={"float64_observations": True})
    obs, _ = env.reset(seed=0)
    assert obs["robot"].dtype == np.float64 and env.observation_space["humans"].dtype == np.float64
    assert env.observation_space.contains(obs)
    with pytest.raises(crowdnav_env.ConfigError, match=r"unknown legacy setting\(s\) \['typo'\]"):
        CrowdNavEnv(legacy={"typo": True})


def test_previous_velocity_collision_tests_with_the_last_steps_human_velocity():
    # A human standing still last step, 0.7 m ahead, moves 1 m/s towards the still robot during
    # dt = 0.25: true motion closes to 0.45 m (gap -0.15: collision); the previous velocity
    # (zero) sees 0.7 m (gap 0.1: discomfort only).
    case = crowdnav_env.Scenario(
        robots=(crowdnav_env.RobotSpec((0.0, 0.0), (0.0, 4.0), math.pi / 2),),
        humans=(crowdnav_env.HumanSpec((0.0, 0.7), (0.0, -4.0), 0.3, 1.0),),
    )
    events = {}
    for legacy in (False, True):
        env = CrowdNavEnv(human_num=1, legacy={"previous_velocity_collision": legacy})
        env.reset(options={"scenario": case})
        _, _, _, _, info = env.step(0)
        events[legacy] = (info["event"], round(info["min_dist"], 6))
    assert events[False][0] == "collision" and events[True] == ("none", 0.1)
