"""The PettingZoo face: API conformance, seeding, per-robot outcomes, K=1 equals the single env."""

from __future__ import annotations

import pickle
import time

import numpy as np
import pytest
from conftest import REPO
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test

import crowdnav_env
from crowdnav_env import ConfigError
from crowdnav_env.gym_env import CrowdNavEnv
from crowdnav_env.parallel_env import CrowdNavParallelEnv

# Discrete indices 1 + h*5 + s at full speed (s = 4): heading 0 = +x, heading 8 = -x.
EAST, WEST, STOP = 1 + 0 * 5 + 4, 1 + 8 * 5 + 4, 0


def _place_robots(env: CrowdNavParallelEnv, positions, goals) -> None:
    """Hand-place the robots after reset (the world is rebuilt so nothing stale remains)."""
    sim = env.unwrapped.sim
    sim.robots.position[:] = positions
    sim.robots.goal[:] = goals
    sim.robots.velocity[:] = 0.0
    sim.human_policy.reset(sim.humans, sim.robots, sim.robot_active)
    sim._build_world()


def _assert_same(a, b) -> None:
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for k in a:
            _assert_same(a[k], b[k])
    elif isinstance(a, (tuple, list)):
        assert type(a) is type(b) and len(a) == len(b)
        for x, y in zip(a, b):
            _assert_same(x, y)
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape
        np.testing.assert_array_equal(a, b)
    else:
        assert a == b and type(a) is type(b), (a, b)


# ---------------------------------------------------------------------------- PettingZoo's tests
class _APIProbeEnv(CrowdNavParallelEnv):
    """PettingZoo's parallel_api_test checks that reset takes ``options`` by passing the made-up
    ``{"options": 1}``, which this env rightly rejects as an unknown key; only that probe is
    mapped to no options here, every other call goes through unchanged."""

    def reset(self, seed=None, options=None):
        return super().reset(seed=seed, options=None if options == {"options": 1} else options)


def test_parallel_api_test():
    parallel_api_test(_APIProbeEnv(robot_num=3, human_num=4), num_cycles=200)


def test_parallel_api_test_continuous_unicycle():
    parallel_api_test(
        _APIProbeEnv(robot_num=2, human_num=2, action_type="continuous", kinematics="unicycle"), num_cycles=200
    )


def test_parallel_seed_test():
    parallel_seed_test(lambda: crowdnav_env.parallel_env(robot_num=3, human_num=3), num_cycles=200)


def test_aec_api_test():
    from pettingzoo.utils.conversions import parallel_to_aec

    aec = parallel_to_aec(_APIProbeEnv(robot_num=2, human_num=3))
    api_test(aec, num_cycles=200)
    assert isinstance(aec.unwrapped, CrowdNavParallelEnv)


# ---------------------------------------------------------------------------- construction
def test_agents_spaces_and_metadata():
    env = crowdnav_env.parallel_env()
    assert env.metadata["name"] == "crowdnav_parallel_v0"
    assert env.possible_agents == ["robot_0", "robot_1"]  # default K = 2
    single = CrowdNavEnv(human_num=5)
    obs, infos = env.reset(seed=1)
    assert env.agents == env.possible_agents
    for a in env.possible_agents:
        assert env.observation_space(a) is env.observation_space(a)
        assert env.action_space(a) is env.action_space(a)
        assert env.action_space(a) == single.action_space
        assert env.observation_space(a)["humans"].shape == (5 + 2 - 1, 5)  # humans, then the other robot
        assert env.observation_space(a).contains(obs[a])
        assert infos[a] == {"time": 0.0, "step": 0}
    assert env.action_space("robot_0") is not env.action_space("robot_1")  # seeded independently
    np.testing.assert_array_equal(env.action_table, single.action_table)
    # robot_0 has the benchmark start and goal; robot_1 sees robot_0 in its last row.
    np.testing.assert_allclose(obs["robot_0"]["robot"][[0, 1, 5, 6]], [0.0, -4.0, 0.0, 4.0])
    np.testing.assert_array_equal(obs["robot_1"]["humans"][5], obs["robot_0"]["robot"][[0, 1, 2, 3, 4]])
    np.testing.assert_array_equal(obs["robot_0"]["mask"], np.ones(6, np.float32))
    with pytest.raises(ValueError, match="robot_7"):
        env.observation_space("robot_7")


def test_single_env_settings_accepted_and_validated():
    env = crowdnav_env.parallel_env(robot_num=4, human_num=2, scenario="square_crossing", robot_visible=True,
                                    human_policy="orca_decentralized", orca={"time_horizon": 3.0})
    env.reset(seed=0)
    assert env.num_agents == 4 and env.max_num_agents == 4
    with pytest.raises(ConfigError, match="robot_num"):
        crowdnav_env.parallel_env(robot_num=0)
    with pytest.raises(ConfigError, match="robot_num"):
        crowdnav_env.parallel_env(robot_num=1.5)
    with pytest.raises(ConfigError, match="unknown setting"):
        crowdnav_env.parallel_env(humans=3)
    with pytest.raises(ValueError, match="render_mode"):
        crowdnav_env.parallel_env(render_mode="human")


def test_overcrowded_scenario_is_refused_quickly_at_construction():
    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match="40 humans and 20 robot.s. cannot fit .*lower human_num or robot_num"):
        crowdnav_env.parallel_env(robot_num=20, human_num=40, circle_radius=2.0)
    assert time.perf_counter() - t0 < 2.0
    with pytest.raises(ConfigError, match="too dense .*could not place robot .*robot_num=14"):  # fits, but jams
        crowdnav_env.parallel_env(robot_num=14, human_num=0, circle_radius=2.0)
    assert time.perf_counter() - t0 < 4.0


# ---------------------------------------------------------------------------- bad action dicts
def test_bad_action_dicts_name_the_agent():
    env = crowdnav_env.parallel_env(robot_num=3, human_num=0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"no action for live agent\(s\) \['robot_2'\]"):
        env.step({"robot_0": STOP, "robot_1": STOP})
    with pytest.raises(ValueError, match="unknown agent 'robot_9'.*robot_0"):
        env.step({"robot_0": STOP, "robot_1": STOP, "robot_2": STOP, "robot_9": STOP})
    with pytest.raises(ValueError, match="robot_1: action must be an integer in \\[0, 81\\)"):
        env.step({"robot_0": STOP, "robot_1": 81, "robot_2": STOP})
    with pytest.raises(ValueError, match="must be a dict"):
        env.step([STOP, STOP, STOP])
    assert env.unwrapped.sim.step_count == 0  # nothing was stepped by the bad calls
    # A finished agent: robot_0 and robot_1 collide head on, robot_2 goes on alone.
    _place_robots(env, [(-0.35, 0.0), (0.35, 0.0), (0.0, -3.0)], [(4.0, 0.0), (-4.0, 0.0), (0.0, 3.0)])
    env.step({"robot_0": EAST, "robot_1": WEST, "robot_2": STOP})
    assert env.agents == ["robot_2"]
    with pytest.raises(ValueError, match="'robot_0', whose episode has ended \\(collision\\).*\\['robot_2'\\]"):
        env.step({"robot_0": STOP, "robot_2": STOP})


def test_step_after_the_end_raises():
    env = crowdnav_env.parallel_env(robot_num=2, human_num=0, time_limit=0.5)
    env.reset(seed=0)
    env.step({"robot_0": STOP, "robot_1": STOP})
    env.step({"robot_0": STOP, "robot_1": STOP})
    assert env.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})


# ---------------------------------------------------------------------------- per-robot outcomes
def test_robot_robot_collision_ends_both_with_the_collision_reward():
    env = crowdnav_env.parallel_env(robot_num=3, human_num=0)
    env.reset(seed=0)
    # Centres 0.7 m apart (gap 0.1 m), each moving at 1 m/s towards the other: contact in the step.
    _place_robots(env, [(-0.35, 0.0), (0.35, 0.0), (0.0, -3.0)], [(4.0, 0.0), (-4.0, 0.0), (0.0, 3.0)])
    obs, rew, term, trunc, info = env.step({"robot_0": EAST, "robot_1": WEST, "robot_2": STOP})
    assert set(obs) == set(rew) == set(term) == set(trunc) == set(info) == {"robot_0", "robot_1", "robot_2"}
    for a in ("robot_0", "robot_1"):
        assert rew[a] == -0.25
        assert term[a] is True and trunc[a] is False
        assert info[a]["event"] == "collision" and info[a]["is_success"] is False
        assert info[a]["reward_terms"] == {"success": 0.0, "collision": -0.25, "discomfort": 0.0}
        assert info[a]["min_dist"] < 0.0
        assert info[a]["time"] == 0.25 and info[a]["step"] == 1
    assert rew["robot_2"] == 0.0 and term["robot_2"] is False and info["robot_2"]["event"] == "none"
    assert env.agents == ["robot_2"]
    # The two that left are masked out of robot_2's view (rows 0 and 1: no humans, robots 0 and 1).
    np.testing.assert_array_equal(obs["robot_2"]["mask"], [0.0, 0.0])
    np.testing.assert_array_equal(obs["robot_2"]["humans"], np.zeros((2, 5), np.float32))
    # The collided robots no longer move.
    pos = env.unwrapped.sim.robots.position[:2].copy()
    env.step({"robot_2": STOP})
    np.testing.assert_array_equal(env.unwrapped.sim.robots.position[:2], pos)


def test_success_leaves_and_the_time_limit_truncates_the_rest():
    env = crowdnav_env.parallel_env(robot_num=2, human_num=0, time_limit=1.0)  # 4 steps
    env.reset(seed=0)
    _place_robots(env, [(0.0, 0.0), (2.0, 2.0)], [(0.2, 0.0), (2.0, -2.0)])
    obs, rew, term, trunc, info = env.step({"robot_0": EAST, "robot_1": STOP})
    assert rew["robot_0"] == 1.0 and term["robot_0"] and info["robot_0"]["is_success"]
    assert info["robot_0"]["event"] == "success"
    assert env.agents == ["robot_1"]
    for t in range(3):
        obs, rew, term, trunc, info = env.step({"robot_1": STOP})
        assert set(obs) == {"robot_1"}
    assert trunc == {"robot_1": True} and term == {"robot_1": False}
    assert info["robot_1"]["event"] == "timeout" and info["robot_1"]["time"] == 1.0
    assert env.agents == []


# ---------------------------------------------------------------------------- seeding
def _rollout(env, seed: int, action_seed: int, steps: int = 200):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(action_seed)
    trace = [obs]
    while env.agents and steps:
        actions = {a: int(rng.integers(81)) for a in env.agents}
        trace.append(env.step(actions))
        steps -= 1
    return trace


def test_seeded_determinism():
    a = _rollout(crowdnav_env.parallel_env(robot_num=3), seed=7, action_seed=0)
    b = _rollout(crowdnav_env.parallel_env(robot_num=3), seed=7, action_seed=0)
    assert len(a) == len(b) > 1
    for x, y in zip(a, b):
        _assert_same(x, y)
    c = _rollout(crowdnav_env.parallel_env(robot_num=3), seed=8, action_seed=0)
    assert not np.array_equal(a[0]["robot_1"]["robot"], c[0]["robot_1"]["robot"])
    # reset() without a seed continues the RNG like gymnasium.Env.
    env = crowdnav_env.parallel_env(robot_num=2)
    first, _ = env.reset(seed=3)
    second, _ = env.reset()
    assert not np.array_equal(first["robot_0"]["humans"], second["robot_0"]["humans"])


@pytest.mark.parametrize(
    "settings",
    [
        {},
        {"human_num": 10, "robot_visible": True},
        {"action_type": "continuous", "kinematics": "unicycle", "nonstop_human": True},
        {"scenario": "square_crossing", "randomize_attributes": True, "human_policy": "orca_decentralized"},
    ],
)
def test_one_robot_equals_the_single_env_exactly(settings):
    for seed in (0, 11):
        single = CrowdNavEnv(**settings)
        par = crowdnav_env.parallel_env(robot_num=1, **settings)
        o1, i1 = single.reset(seed=seed)
        o2, i2 = par.reset(seed=seed)
        _assert_same(o1, o2["robot_0"])
        _assert_same(i1, i2["robot_0"])
        single.action_space.seed(seed)
        done, steps = False, 0
        while not done:
            action = single.action_space.sample()
            s1 = single.step(action)
            s2 = par.step({"robot_0": action})
            for x, y in zip(s1, s2):
                _assert_same(x, y["robot_0"])
            done = s1[2] or s1[3]
            steps += 1
        assert par.agents == []
        assert steps > 1


# ---------------------------------------------------------------------------- AEC, pickling, render
def test_aec_collision_reaches_both_agents():
    aec = crowdnav_env.env(robot_num=2, human_num=0)
    aec.reset(seed=0)
    _place_robots(aec.unwrapped, [(-0.35, 0.0), (0.35, 0.0)], [(4.0, 0.0), (-4.0, 0.0)])
    aec.step(EAST)
    aec.step(WEST)
    for agent in aec.agent_iter():
        _, reward, term, _trunc, info = aec.last()
        assert term and reward == -0.25 and info["event"] == "collision"
        aec.step(None)
    assert aec.agents == []


def test_pickle_round_trip_mid_episode():
    env = crowdnav_env.parallel_env(robot_num=2, human_num=5)
    env.reset(seed=5)
    for _ in range(3):
        env.step({a: 13 for a in env.agents})
    clone = pickle.loads(pickle.dumps(env))
    assert clone.agents == env.agents
    for _ in range(5):
        if not env.agents:
            break
        actions = {a: 29 for a in env.agents}
        _assert_same(env.step(actions), clone.step(actions))


def test_render_rgb_array():
    pytest.importorskip("matplotlib")
    env = crowdnav_env.parallel_env(robot_num=2, human_num=2, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    env.close()


def test_multi_robot_example_runs(capsys):
    import runpy

    example = runpy.run_path(str(REPO / "examples" / "multi_robot.py"))
    example["main"](["--robots", "2", "--humans", "3", "--episodes", "1"])
    out = capsys.readouterr().out
    assert "episode 0 (seed 0): robot_0:" in out and "robot_1:" in out and "robot outcomes:" in out
    example["main"](["--policy", "mp-rgl-multistep", "--robots", "3", "--humans", "2", "--episodes", "1"])
    out = capsys.readouterr().out
    assert "robot_2:" in out and "robot outcomes:" in out


@pytest.mark.parametrize("visible", [False, True])
def test_humans_see_the_robots_only_when_visible(visible):
    env = crowdnav_env.parallel_env(robot_num=2, human_num=1, robot_visible=visible)
    env.reset(seed=0)
    sim = env.unwrapped.sim
    # The human walks along +y at x = 0; robot_1 stands 1 m ahead of it, robot_0 is far away.
    sim.humans.position[0], sim.humans.goal[0], sim.humans.velocity[0] = (0.0, 0.0), (0.0, 4.0), 0.0
    _place_robots(env, [(3.0, -3.0), (0.0, 1.0)], [(3.0, 3.0), (0.0, -3.0)])
    env.step({"robot_0": STOP, "robot_1": STOP})
    v = sim.humans.velocity[0]
    if visible:
        assert v[1] < 0.5  # it gives way to robot_1
    else:
        np.testing.assert_allclose(v, [0.0, 1.0], atol=1e-6)  # straight through, as in the paper
