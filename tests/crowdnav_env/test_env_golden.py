"""Golden values computed by hand: goal timing, continuous-time collision, discomfort, outcomes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import place, straight_to_goal_action

from crowdnav_env.gym_env import CrowdNavEnv


def test_straight_line_reaches_goal_on_step_31(make_env):
    env = make_env(human_num=0)
    a = straight_to_goal_action(env)
    rewards = []
    for step in range(1, 200):
        obs, r, term, trunc, info = env.step(a)
        rewards.append(r)
        if term or trunc:
            break
    # 8 m at 1 m/s: after 31 steps of 0.25 s the robot is 0.25 m < 0.3 m (its radius) from the goal.
    assert step == 31 and term and not trunc
    assert info["event"] == "success" and info["is_success"]
    assert info["time"] == pytest.approx(7.75)
    assert rewards == [0.0] * 30 + [1.0]
    assert info["min_dist"] == math.inf
    np.testing.assert_allclose(obs["robot"][:2], [0.0, 3.75], atol=1e-6)


def test_head_on_pass_through_inside_one_step_is_a_collision(make_env):
    # dt = 1 s, both at 1 m/s head on, 1 m apart: they swap places, 1 m apart again at the end
    # of the step (no overlap at either end point), but overlap in the middle.
    env = make_env(human_num=1, time_step=1.0, action_type="continuous")
    place(env, robot_pos=(0.0, -0.5), robot_goal=(0.0, 4.0), humans=[((0.0, 0.5), (0.0, -4.0))])
    _, r, term, trunc, info = env.step(np.array([0.0, 1.0], np.float32))
    robot, human = env.sim.robots.position[0], env.sim.humans.position[0]
    np.testing.assert_allclose(robot, [0.0, 0.5], atol=1e-6)
    np.testing.assert_allclose(human, [0.0, -0.5], atol=1e-5)
    assert np.hypot(*(robot - human)) > 0.6  # end points alone would miss it
    assert info["event"] == "collision" and term and not trunc
    assert r == -0.25
    assert info["min_dist"] == pytest.approx(-0.6, abs=1e-5)  # centres meet: gap -(0.3 + 0.3)
    assert info["reward_terms"] == {"success": 0.0, "collision": -0.25, "discomfort": 0.0}


def test_discomfort_reward_for_hand_computed_dmin(make_env):
    # A still robot at the origin; a human crosses in front along y = 0.7 at 1 m/s from
    # x = -0.1: the closest centre distance 0.7 m happens inside the step (t = 0.1 s), so
    # d_min = 0.7 - 0.6 = 0.1 m and the reward is (0.1 - 0.2) * 0.5 * 0.25 = -0.0125.
    env = make_env(human_num=1)
    place(env, robot_pos=(0.0, 0.0), robot_goal=(0.0, 4.0), humans=[((-0.1, 0.7), (9.9, 0.7))])
    _, r, term, trunc, info = env.step(0)
    assert info["min_dist"] == pytest.approx(0.1, abs=1e-6)
    assert r == pytest.approx(-0.0125, abs=1e-7)
    assert info["reward_terms"]["discomfort"] == pytest.approx(r)
    assert info["event"] == "none" and not term and not trunc


def test_no_discomfort_beyond_threshold(make_env):
    env = make_env(human_num=1)
    place(env, robot_pos=(0.0, 0.0), robot_goal=(0.0, 4.0), humans=[((-0.1, 0.85), (9.9, 0.85))])
    _, r, *_ , info = env.step(0)
    assert info["min_dist"] == pytest.approx(0.25, abs=1e-6) and r == 0.0


def test_truncation_at_time_limit_after_120_steps(make_env):
    env = make_env(human_num=0)
    for step in range(1, 200):
        _, r, term, trunc, info = env.step(0)
        if term or trunc:
            break
    assert step == 120 and trunc and not term
    assert info["event"] == "timeout" and not info["is_success"] and r == 0.0
    assert info["time"] == pytest.approx(30.0)


def test_success_on_the_last_step_beats_timeout(make_env):
    env = make_env(human_num=0, time_limit=7.75)
    a = straight_to_goal_action(env)
    for step in range(1, 40):
        _, r, term, trunc, info = env.step(a)
        if term or trunc:
            break
    assert step == 31 and term and not trunc and info["event"] == "success" and r == 1.0


def test_collision_beats_success_on_one_step(make_env):
    # The robot reaches its goal this step, but a human sits on the goal.
    env = make_env(human_num=1, action_type="continuous")
    place(env, robot_pos=(0.0, 3.8), robot_goal=(0.0, 4.0), humans=[((0.0, 4.3), (0.0, 4.3))])
    _, r, term, trunc, info = env.step(np.array([0.0, 1.0], np.float32))
    assert info["event"] == "collision" and r == -0.25 and term


def test_collision_beats_timeout_on_the_last_step(make_env):
    env = make_env(human_num=1, time_limit=0.25, action_type="continuous")
    place(env, robot_pos=(0.0, 0.0), robot_goal=(0.0, 4.0), humans=[((0.0, 0.7), (0.0, 0.7))])
    _, r, term, trunc, info = env.step(np.array([0.0, 1.0], np.float32))
    assert info["event"] == "collision" and term and not trunc and r == -0.25


def test_unicycle_turns_then_moves(make_env):
    env = make_env(human_num=0, kinematics="unicycle")
    # heading change number 15 = +60 deg at full speed (speed number 4)
    obs, *_ = env.step(1 + 15 * 5 + 4)
    theta = math.pi / 2 + math.pi / 3
    np.testing.assert_allclose(obs["robot"][8], theta, atol=1e-6)
    np.testing.assert_allclose(obs["robot"][2:4], [math.cos(theta), math.sin(theta)], atol=1e-6)
    np.testing.assert_allclose(obs["robot"][:2], [0.25 * math.cos(theta), -4 + 0.25 * math.sin(theta)], atol=1e-6)


def test_continuous_holonomic_speed_limit(make_env):
    env = make_env(human_num=0, action_type="continuous")
    obs, *_ = env.step(np.array([1.0, 1.0], np.float32))  # |command| = sqrt 2 > 1
    np.testing.assert_allclose(obs["robot"][2:4], [math.sqrt(0.5)] * 2, atol=1e-6)


def test_discrete_action_table_speeds_and_order():
    env = CrowdNavEnv()
    t = env.action_table
    assert t.shape == (81, 2) and np.all(t[0] == 0)
    speeds = np.hypot(t[1:6, 0], t[1:6, 1])
    np.testing.assert_allclose(
        speeds, [0.12885, 0.28623, 0.47845, 0.71324, 1.0], atol=1e-5
    )  # (e^((i+1)/5) - 1) / (e - 1)
    np.testing.assert_allclose(np.degrees(np.arctan2(t[1 + 5 * 3, 1], t[1 + 5 * 3, 0])), 67.5)


def test_human_num_zero_is_an_empty_crowd(make_env):
    env = make_env(human_num=0)
    obs, _ = env.reset(seed=1)
    assert obs["humans"].shape == (1, 5) and obs["mask"].tolist() == [0.0]
