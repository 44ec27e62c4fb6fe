"""Configuration fuzzing of the PettingZoo env ``crowdnav_env.parallel_env``.

The contract of tests/crowdnav_env/test_fuzz_env_config.py, per robot: every draw of settings (``robot_num``
included) either raises ``ConfigError`` (construction, or reset for a crowd the spawner cannot
place) or runs one full episode in which every robot leaves ``agents`` by ``max_steps``, with
finite observations inside each agent's observation space and finite rewards, within a bounded
wall time per example.
"""

from __future__ import annotations

import math

import pytest
from fuzz_support import FUZZ, Budget, RespawnError, assert_finite_obs, env_settings
from hypothesis import event, given
from hypothesis import strategies as st

import crowdnav_env
from crowdnav_env import ConfigError
from crowdnav_env.reward import EVENTS


def run_parallel_episode(kwargs: dict, seed: int, respawn_bug_ok: bool = False) -> str:
    budget = Budget()
    try:
        env = crowdnav_env.parallel_env(**kwargs)
    except ConfigError as e:
        assert str(e)
        return "config_error"
    try:
        obs, infos = env.reset(seed=seed)
    except ConfigError as e:
        assert "could not place" in str(e) or "cannot fit" in str(e), f"reset raised an unexpected ConfigError: {e}"
        budget.check("giving up the spawn")
        return "spawn_error"
    assert set(obs) == set(env.possible_agents) == set(env.agents)
    for a, o in obs.items():
        assert_finite_obs(o, env.observation_space(a), f"reset ({a})")
    max_steps = env.config.max_steps
    ended: dict[str, str] = {}
    for step in range(1, max_steps + 1):
        actions = {}
        for a in env.agents:
            space = env.action_space(a)
            space.seed(seed + step + len(actions))
            actions[a] = space.sample()
        try:
            obs, rewards, terms, truncs, infos = env.step(actions)
        except ConfigError as e:
            if "(respawn)" in str(e):
                if respawn_bug_ok:
                    return "respawn_error (known bug)"
                raise RespawnError(str(e)) from e
            raise
        assert set(obs) == set(actions) == set(rewards) == set(terms) == set(truncs) == set(infos)
        for a in actions:
            where = f"step {step}/{max_steps} ({a})"
            assert_finite_obs(obs[a], env.observation_space(a), where)
            assert isinstance(rewards[a], float) and math.isfinite(rewards[a]), f"{where}: reward {rewards[a]!r}"
            assert infos[a]["event"] in EVENTS
            if terms[a] or truncs[a]:
                assert a not in env.agents
                ended[a] = infos[a]["event"]
        if not env.agents:
            break
    assert not env.agents, f"robots {env.agents} still live after max_steps={max_steps}"
    assert set(ended) == set(env.possible_agents)
    budget.check(f"one episode of {kwargs}")
    return "ran"


@FUZZ
@given(kwargs=env_settings(robot_num=True), seed=st.integers(0, 2**32 - 1))
def test_fuzz_parallel_env_settings(kwargs, seed):
    event(run_parallel_episode(kwargs, seed))


def test_harness_outcomes():
    assert run_parallel_episode({"robot_num": 3}, 0) == "ran"
    assert run_parallel_episode({"robot_num": 0}, 0) == "config_error"
    assert run_parallel_episode({"robot_num": 2.0}, 0) == "config_error"
    # too dense to place: refused when the env is built
    assert run_parallel_episode({"robot_num": 40, "human_num": 40, "circle_radius": 1.0}, 0) == "config_error"


@pytest.mark.parametrize("robot_num, human_num", [(1, 0), (1, 12), (4, 0), (4, 8)])
def test_parallel_env_edge_counts(robot_num, human_num):
    assert run_parallel_episode({"robot_num": robot_num, "human_num": human_num}, 3) == "ran"
