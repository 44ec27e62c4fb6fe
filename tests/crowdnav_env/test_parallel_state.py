"""PettingZoo state(): the global state lies in state_space, with the documented layout."""

from __future__ import annotations

import numpy as np
import pytest

import crowdnav_env


@pytest.mark.parametrize("kwargs", [{}, {"scenario": "obstacle_field"}, {"scenario": "corridor", "circle_radius": 5.0},
                                    {"randomize_attributes": True, "kinematics": "unicycle"}])
def test_state_is_in_state_space_through_whole_episodes(kwargs):
    env = crowdnav_env.parallel_env(robot_num=3, **kwargs)
    rng = np.random.default_rng(0)
    for seed in range(3):
        env.reset(seed=seed)
        assert env.state() in env.state_space
        while env.agents:
            env.step({a: int(rng.integers(81)) for a in env.agents})
            s = env.state()
            assert s in env.state_space, (kwargs, seed)


def test_state_layout_holds_robots_humans_flags_obstacles_and_clock():
    env = crowdnav_env.parallel_env(robot_num=2, human_num=3, scenario="doorway")
    env.reset(seed=4)
    env.step({"robot_0": 0, "robot_1": 0})
    s = env.state()
    assert s.shape == (9 * 2 + 9 * 3 + 2 + 4 * 2 + 1,) == env.state_space.shape
    np.testing.assert_allclose(s[:9], env.sim.robots.full_state()[0], atol=1e-6)
    np.testing.assert_allclose(s[18:27], env.sim.humans.full_state()[0], atol=1e-6)
    np.testing.assert_array_equal(s[45:47], [1.0, 1.0])
    np.testing.assert_allclose(s[47:55], env.sim.obstacle_edges.ravel(), atol=1e-6)
    assert s[-1] == 0.25


def test_state_before_reset_raises():
    with pytest.raises(RuntimeError, match="reset"):
        crowdnav_env.parallel_env().state()
