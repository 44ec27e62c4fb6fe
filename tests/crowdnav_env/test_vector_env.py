"""Vectorised single-robot envs: Gymnasium's sync/async vector envs, pickling, SB3 vec envs."""

from __future__ import annotations

import functools
import pickle

import gymnasium as gym
import numpy as np
import pytest

import crowdnav_env  # noqa: F401  (registers the ids)
from crowdnav_env.gym_env import CrowdNavEnv
from crowdnav_env.vector import make_env_fn, make_sb3_vec_env

N = 8


def _single_rollout(seed: int, actions: np.ndarray):
    """Observations and rewards of one unwrapped env for a fixed action sequence (no autoreset:
    the sequence is short enough that no episode ends)."""
    env = CrowdNavEnv()
    obs, _ = env.reset(seed=seed)
    out = [obs]
    rewards = []
    for a in actions:
        obs, r, term, trunc, _ = env.step(int(a))
        assert not (term or trunc)
        out.append(obs)
        rewards.append(r)
    return out, np.array(rewards)


# Five steps of stopping then creeping along +y: nobody's episode ends, whatever the seed.
ACTIONS = np.array([0, 0, 21, 21, 0])


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_make_vec_matches_the_single_env(mode):
    envs = gym.make_vec("CrowdCircle-v0", num_envs=N, vectorization_mode=mode)
    try:
        assert envs.num_envs == N
        assert envs.single_observation_space == CrowdNavEnv().observation_space
        obs, _ = envs.reset(seed=100)
        trace = [obs]
        rewards = []
        for a in ACTIONS:
            obs, r, term, trunc, info = envs.step(np.full(N, a))
            assert not term.any() and not trunc.any()
            assert set(info) >= {"is_success", "event", "reward_terms", "min_dist", "time", "step"}
            trace.append(obs)
            rewards.append(r)
        rewards = np.array(rewards)
        for i in range(N):
            single, single_r = _single_rollout(100 + i, ACTIONS)
            for t, (v, s) in enumerate(zip(trace, single)):
                for key in s:
                    np.testing.assert_array_equal(v[key][i], s[key], err_msg=f"env {i} step {t} {key}")
            np.testing.assert_array_equal(rewards[:, i], single_r)
    finally:
        envs.close()


def test_make_vec_async_forkserver():
    # Workers that import nothing from the parent still build the env from its entry point.
    envs = gym.make_vec(
        "CrowdCircle-v0", num_envs=2, vectorization_mode="async", vector_kwargs={"context": "forkserver"}
    )
    try:
        obs, _ = envs.reset(seed=3)
        single, _ = CrowdNavEnv().reset(seed=4)
        np.testing.assert_array_equal(obs["humans"][1], single["humans"])
    finally:
        envs.close()


@pytest.mark.parametrize(
    "make", [lambda: CrowdNavEnv(human_num=4, robot_visible=True), lambda: gym.make("CrowdCircle-v0")]
)
def test_pickle_round_trip_mid_episode(make):
    env = make()
    env.reset(seed=9)
    for _ in range(4):
        env.step(17)
    clone = pickle.loads(pickle.dumps(env))
    for a in (3, 40, 0, 77, 25, 25):
        s1, s2 = env.step(a), clone.step(a)
        for key in s1[0]:
            np.testing.assert_array_equal(s1[0][key], s2[0][key])
        assert s1[1:] == s2[1:]
        if s1[2] or s1[3]:
            break
    # A fresh env pickles too, and the clone resets to the same episode.
    fresh = pickle.loads(pickle.dumps(make()))
    np.testing.assert_array_equal(fresh.reset(seed=2)[0]["humans"], make().reset(seed=2)[0]["humans"])


def test_env_fn_is_picklable():
    fn = pickle.loads(pickle.dumps(make_env_fn("CrowdCircle-v0", human_num=3)))
    env = fn()
    assert env.observation_space["humans"].shape == (3, 5)


@pytest.mark.parametrize("vec_env_cls", ["dummy", "subproc"])
def test_sb3_vec_envs(vec_env_cls):
    venv = make_sb3_vec_env("CrowdCircle-v0", n_envs=2, vec_env_cls=vec_env_cls, seed=50)
    try:
        obs = venv.reset()
        for i in range(2):
            single, _ = CrowdNavEnv().reset(seed=50 + i)
            for key in single:
                np.testing.assert_array_equal(obs[key][i], single[key])
        obs, rewards, dones, infos = venv.step(np.array([0, 21]))
        assert rewards.shape == (2,) and dones.shape == (2,) and len(infos) == 2
        assert "is_success" in infos[0]
    finally:
        venv.close()


def test_sb3_vec_envs_accept_plain_factories():
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    dummy = DummyVecEnv([lambda: gym.make("CrowdCircle-v0")] * 2)
    assert dummy.reset()["robot"].shape == (2, 9)
    dummy.close()
    # The module-qualified id works in forkserver / spawn workers without any helper.
    sub = SubprocVecEnv([functools.partial(gym.make, "crowdnav_env:CrowdCircle-v0")] * 2, start_method="spawn")
    try:
        assert sub.reset()["robot"].shape == (2, 9)
    finally:
        sub.close()


def test_make_sb3_vec_env_rejects_bad_input():
    with pytest.raises(ValueError, match="vec_env_cls"):
        make_sb3_vec_env(vec_env_cls="ray")
    with pytest.raises(ValueError, match="n_envs"):
        make_sb3_vec_env(n_envs=0)
