"""The batched vector env: bit for bit B single envs (SyncVectorEnv over gym.make), its SB3 adapter, bad input."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import crowdnav_env
from crowdnav_env.batched import BatchedCrowdEnv
from crowdnav_env.gym_env import CrowdNavEnv

NEXT, SAME = AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP


def assert_same(a, b, path="") -> None:
    """Equal structure, dtypes and values (bit for bit; NaN equals NaN) of nested tuples, dicts and arrays."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), f"{path}: keys {sorted(a)} != {sorted(b)}"
        for key in a:
            assert_same(a[key], b[key], f"{path}/{key}")
    elif isinstance(a, tuple):
        assert isinstance(b, tuple) and len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, f"{path}[{i}]")
    elif isinstance(a, np.ndarray) and a.dtype == object:
        assert isinstance(b, np.ndarray) and b.dtype == object and a.shape == b.shape, path
        for i, (x, y) in enumerate(zip(a, b)):
            if x is None or y is None:
                assert x is None and y is None, f"{path}[{i}]"
            else:
                assert_same(x, y, f"{path}[{i}]")
    else:
        x, y = np.asarray(a), np.asarray(b)
        assert x.dtype == y.dtype and x.shape == y.shape, f"{path}: {x.dtype}{x.shape} != {y.dtype}{y.shape}"
        assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), f"{path}: {x} != {y}"


def run_both(num_envs: int, steps: int, mode: AutoresetMode, seed: int = 11, env_id: str = "CrowdCircle-v0",
             options: dict | None = None, **kwargs) -> int:
    """Step the batched env and SyncVectorEnv over single envs with the same random actions, asserting
    equal returns at every reset and step; returns the number of episodes that ended."""
    batched = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", autoreset_mode=mode,
                           **kwargs)
    single = SyncVectorEnv([lambda: gym.make(env_id, **kwargs) for _ in range(num_envs)], autoreset_mode=mode)
    assert_same(batched.reset(seed=seed, options=options), single.reset(seed=seed, options=options), "reset")
    batched.action_space.seed(seed)
    ended = 0
    for t in range(steps):
        action = batched.action_space.sample()
        out = batched.step(action)
        assert_same(out, single.step(action), f"step {t}")
        ended += int((out[2] | out[3]).sum())
    return ended


@pytest.mark.parametrize("num_envs", [1, 3, 8])
@pytest.mark.parametrize("mode", [NEXT, SAME])
@pytest.mark.parametrize("kwargs", [{}, {"action_type": "continuous"}, {"robot_visible": True}],
                         ids=["discrete", "continuous", "visible"])
def test_batched_env_equals_single_envs_bit_for_bit_over_whole_episodes_with_autoreset(num_envs, mode, kwargs):
    ended = run_both(num_envs, 300, mode, **kwargs)
    assert ended >= num_envs  # every sub-env ended (and was autoreset) at least once on average


@pytest.mark.parametrize("kwargs", [
    {"kinematics": "unicycle"},
    {"kinematics": "unicycle", "action_type": "continuous"},
    {"human_num": 0},
    {"human_num": 10, "randomize_attributes": True},
    {"nonstop_human": True, "human_num": 8},
    {"human_policy": "orca_decentralized", "human_num": 3},
    {"legacy": True},
    {"scenario": "square_crossing"},
    # a 1 m ORCA margin makes RVO2 exceed v_pref often: capped velocities must be written back to RVO2
    {"orca": {"radius_margin": 1.0}, "human_num": 10, "robot_visible": True},
], ids=["unicycle", "unicycle-continuous", "no-humans", "randomized", "nonstop", "decentralized", "legacy",
        "square", "capped-speeds"])
def test_batched_env_equals_single_envs_bit_for_bit_in_other_settings(kwargs):
    for mode in (NEXT, SAME):
        run_both(3, 250, mode, **kwargs)


def test_goal_test_decides_like_math_hypot_where_np_hypot_rounds_differently():
    import math

    from crowdnav_env.batched import _within

    rng = np.random.default_rng(0)
    offset = rng.normal(size=(50_000, 2))
    # radii within a few ulp of the distance: where np.hypot and math.hypot (the single env's) can disagree
    radius = np.hypot(offset[:, 0], offset[:, 1]) * (1.0 + rng.integers(-2, 3, len(offset)) * 1e-16)
    expected = [math.hypot(x, y) < r for (x, y), r in zip(offset.tolist(), radius.tolist())]
    assert (np.hypot(offset[:, 0], offset[:, 1]) < radius).tolist() != expected  # the case exists
    assert _within(offset, radius).tolist() == expected


def test_reset_scenario_option_applies_to_that_reset_only_as_in_the_single_env():
    env = CrowdNavEnv()
    env.reset(seed=5)
    for mode in (NEXT, SAME):
        assert run_both(2, 250, mode, options={"scenario": env.sim.scenario}) >= 2


def test_reset_seed_list_and_none_seed_each_sub_env_like_the_single_env():
    env = BatchedCrowdEnv(3)
    obs, _ = env.reset(seed=[4, None, 9])
    for i, s in ((0, 4), (2, 9)):
        single, _ = CrowdNavEnv().reset(seed=s)
        for key in single:
            np.testing.assert_array_equal(obs[key][i], single[key])
    with pytest.raises(ValueError, match="seed must be None, an int or a list of 3"):
        env.reset(seed=[1, 2])


def test_make_vec_defaults_to_the_batched_env_only_in_worlds_without_obstacles():
    assert isinstance(gym.make_vec("CrowdSquare-v0", num_envs=2).unwrapped, BatchedCrowdEnv)
    envs = gym.make_vec("CrowdCorridor-v0", num_envs=2)
    assert isinstance(envs, gym.vector.SyncVectorEnv)
    envs.close()


def test_make_vec_with_vector_entry_point_returns_the_batched_env_with_the_kwargs():
    for env_id in ("CrowdCircle-v0", "CrowdSquare-v0"):
        assert gym.spec(env_id).vector_entry_point == "crowdnav_env.batched:BatchedCrowdEnv"
    envs = gym.make_vec("CrowdCircle-v0", num_envs=64, vectorization_mode="vector_entry_point", human_num=7,
                        action_type="continuous")
    assert isinstance(envs, BatchedCrowdEnv)
    assert envs.num_envs == 64 and envs.config.human_num == 7
    single = CrowdNavEnv(human_num=7, action_type="continuous")
    assert envs.single_observation_space == single.observation_space
    assert envs.single_action_space == single.action_space
    assert envs.action_space == gym.vector.utils.batch_space(single.action_space, 64)
    assert envs.observation_space == gym.vector.utils.batch_space(single.observation_space, 64)
    assert envs.metadata["autoreset_mode"] is NEXT
    assert gym.make_vec("CrowdCircle-v0", num_envs=2, vectorization_mode="vector_entry_point",
                        autoreset_mode="SameStep").metadata["autoreset_mode"] is SAME
    obs, _ = envs.reset(seed=0)
    assert envs.observation_space.contains(obs)


def test_sub_env_is_the_single_env_which_passes_gymnasiums_env_checker():
    envs = BatchedCrowdEnv(2, robot_visible=True)
    single = CrowdNavEnv(robot_visible=True)
    assert single.config == envs.config
    check_env(single, skip_render_check=True)


def test_record_episode_statistics_reports_each_episodes_return_and_length():
    envs = gym.wrappers.vector.RecordEpisodeStatistics(BatchedCrowdEnv(4))
    envs.reset(seed=2)
    envs.action_space.seed(2)
    returns, lengths = np.zeros(4), np.zeros(4, dtype=int)
    for _ in range(300):
        _, reward, term, trunc, info = envs.step(envs.action_space.sample())
        returns += reward
        lengths += 1
        done = term | trunc
        if done.any():
            np.testing.assert_allclose(info["episode"]["r"][done], returns[done], rtol=1e-5)
            np.testing.assert_array_equal(info["episode"]["l"][done], lengths[done])
            assert info["is_success"][done].tolist() == [e == "success" for e in info["event"][done]]
            returns[done], lengths[done] = 0.0, -1  # NEXT_STEP: the next call resets, with no transition
            return
    pytest.fail("no episode ended in 300 steps")


@pytest.mark.parametrize("num_envs", [0, -1, 2.5, True])
def test_num_envs_must_be_a_positive_integer(num_envs):
    with pytest.raises(ValueError, match=f"num_envs must be an integer >= 1, got {num_envs!r}"):
        BatchedCrowdEnv(num_envs)


def test_bad_actions_raise_one_clear_error_naming_the_sub_env():
    envs = BatchedCrowdEnv(3)
    with pytest.raises(RuntimeError, match="call reset"):
        envs.step(np.zeros(3, dtype=int))
    envs.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions must be an integer array of shape \(3,\).*got shape \(2,\)"):
        envs.step(np.zeros(2, dtype=int))
    with pytest.raises(ValueError, match=r"action of sub-env 1 must be an integer in \[0, 81\), got 81"):
        envs.step(np.array([0, 81, 0]))
    cont = BatchedCrowdEnv(2, action_type="continuous")
    cont.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions must have shape \(2, 2\), got shape \(2,\)"):
        cont.step(np.zeros(2))
    with pytest.raises(ValueError, match="action of sub-env 0 must be finite"):
        cont.step(np.array([[np.nan, 0.0], [0.0, 0.0]]))
    with pytest.raises(ValueError, match="action of sub-env 1 .* is outside the action space"):
        cont.step(np.array([[0.0, 0.0], [2.0, 0.0]]))


def test_unbatchable_settings_raise_one_clear_error():
    with pytest.raises(ValueError, match="does not batch worlds with static obstacles .scenario='corridor'"):
        BatchedCrowdEnv(2, scenario="corridor", circle_radius=5.0)
    with pytest.raises(ValueError, match="does not render"):
        BatchedCrowdEnv(2, render_mode="rgb_array")
    with pytest.raises(ValueError, match=r"autoreset_mode must be one of \['NextStep', 'SameStep'\]"):
        BatchedCrowdEnv(2, autoreset_mode="Disabled")
    with pytest.raises(TypeError, match="robot_num"):
        BatchedCrowdEnv(2, robot_num=2)
    with pytest.raises(crowdnav_env.ConfigError, match="unknown setting"):
        BatchedCrowdEnv(2, humans=3)


# ---------------------------------------------------------------------- SB3 adapter
sb3 = pytest.importorskip("stable_baselines3")


@pytest.mark.parametrize("action_type", ["discrete", "continuous"])
def test_sb3_adapter_equals_dummy_vec_env_of_single_envs(action_type):
    from crowdnav_env.vector import make_sb3_vec_env

    batched = make_sb3_vec_env("CrowdCircle-v0", 4, vec_env_cls="batched", seed=3, action_type=action_type)
    dummy = make_sb3_vec_env("CrowdCircle-v0", 4, vec_env_cls="dummy", seed=3, action_type=action_type)
    assert_same(batched.reset(), dummy.reset())
    batched.action_space.seed(0)
    ended = 0
    for t in range(300):
        action = np.stack([batched.action_space.sample() for _ in range(4)])
        (obs, reward, done, infos), (obs_d, reward_d, done_d, infos_d) = batched.step(action), dummy.step(action)
        assert_same((obs, reward, done), (obs_d, reward_d, done_d), f"step {t}")
        for info, info_d in zip(infos, infos_d):
            info, info_d = dict(info), dict(info_d)
            final, final_d = info.pop("terminal_observation", None), info_d.pop("terminal_observation", None)
            assert (final is None) == (final_d is None)
            if final is not None:
                assert_same(final, final_d)
            episode, episode_d = info.pop("episode", None), info_d.pop("episode", None)  # VecMonitor vs Monitor
            assert (episode is None) == (episode_d is None)
            if episode is not None:
                assert episode["l"] == episode_d["l"] and episode["is_success"] == episode_d["is_success"]
                assert abs(float(episode["r"]) - episode_d["r"]) < 1e-5
            assert info == info_d, f"step {t}"
        ended += int(done.sum())
    assert ended >= 4
    assert batched.unwrapped.reset_infos == dummy.reset_infos  # (VecMonitor keeps a list of its own)


def test_sb3_adapter_spaces_pass_sb3_checks_and_ppo_learns_on_it():
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_checker import check_env as sb3_check_env
    from stable_baselines3.common.env_util import is_wrapped  # noqa: F401  (SB3 importable)
    from stable_baselines3.common.utils import check_for_correct_spaces

    from crowdnav_env.vector import make_sb3_vec_env

    venv = make_sb3_vec_env("CrowdCircle-v0", 8, vec_env_cls="batched", seed=0)
    single = CrowdNavEnv()
    sb3_check_env(single, warn=False, skip_render_check=True)  # each sub-env is this env
    check_for_correct_spaces(venv, single.observation_space, single.action_space)
    model = PPO("MultiInputPolicy", venv, n_steps=32, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(256)
    assert model.num_timesteps >= 256


def test_sb3_adapter_rejects_an_autoreset_mode_and_a_start_method():
    from crowdnav_env.batched_sb3 import SB3BatchedVecEnv
    from crowdnav_env.vector import make_sb3_vec_env

    with pytest.raises(ValueError, match="sets autoreset_mode itself"):
        SB3BatchedVecEnv(2, autoreset_mode="NextStep")
    with pytest.raises(ValueError, match="start_method is for vec_env_cls='subproc'"):
        make_sb3_vec_env(n_envs=2, vec_env_cls="batched", start_method="spawn")
