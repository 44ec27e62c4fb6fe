"""Potential-based progress shaping: the term on a step by hand, telescoping over an episode."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import crowdnav_env  # noqa: F401
from rgl_agent.sb3 import ProgressRewardWrapper

GAMMA = 0.974004
STRAIGHT_UP = 1 + 4 * 5 + 4  # heading 90 deg, 1 m/s


def test_progress_term_of_one_step_straight_at_the_goal_by_hand():
    """From (0, -4) to (0, 4), one 0.25 s step at 1 m/s along +y leaves 7.75 m: with scale 2,
    F = 0.974004 * (-2 * 7.75) - (-2 * 8) = 16 - 15.097062 = 0.902938."""
    env = ProgressRewardWrapper(gym.make("CrowdCircle-v0"), scale=2.0, gamma=GAMMA)
    raw = gym.make("CrowdCircle-v0")
    env.reset(seed=0)
    raw.reset(seed=0)
    _, reward, terminated, _, info = env.step(STRAIGHT_UP)
    _, raw_reward, _, _, raw_info = raw.step(STRAIGHT_UP)
    assert not terminated
    assert info["reward_terms"]["progress"] == pytest.approx(0.902938, abs=1e-5)
    assert reward == pytest.approx(raw_reward + 0.902938, abs=1e-5)
    assert {k: info["reward_terms"][k] for k in raw_info["reward_terms"]} == raw_info["reward_terms"]
    assert info["is_success"] == raw_info["is_success"] and info["event"] == raw_info["event"]


@pytest.mark.parametrize("seed", [100, 101, 102, 103])
def test_discounted_shaping_over_an_episode_telescopes_to_minus_the_start_potential(seed):
    """sum_t gamma^t F_t = gamma^T Phi(s_T) - Phi(s_0), Phi(s_T) = 0 when the episode terminated;
    the shaped reward minus the env's own is F on every step."""
    scale = 0.7
    env = ProgressRewardWrapper(gym.make("CrowdCircle-v0"), scale=scale, gamma=GAMMA)
    raw = gym.make("CrowdCircle-v0")
    obs, _ = env.reset(seed=seed)
    raw.reset(seed=seed)
    phi0 = -scale * math.hypot(obs["robot"][5] - obs["robot"][0], obs["robot"][6] - obs["robot"][1])
    rng = np.random.default_rng(seed)
    total, t, done = 0.0, 0, False
    while not done:
        a = STRAIGHT_UP if rng.random() < 0.6 else int(rng.integers(81))
        obs, reward, terminated, truncated, info = env.step(a)
        _, raw_reward, *_ = raw.step(a)
        assert reward - raw_reward == pytest.approx(info["reward_terms"]["progress"], abs=1e-12)
        total += GAMMA**t * info["reward_terms"]["progress"]
        t += 1
        done = terminated or truncated
    phi_t = 0.0 if terminated else -scale * math.hypot(obs["robot"][5] - obs["robot"][0],
                                                       obs["robot"][6] - obs["robot"][1])
    assert total == pytest.approx(GAMMA**t * phi_t - phi0, abs=1e-9)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"scale": 0.0, "gamma": GAMMA}, "scale"),
        ({"scale": -1.0, "gamma": GAMMA}, "scale"),
        ({"scale": math.nan, "gamma": GAMMA}, "scale"),
        ({"scale": True, "gamma": GAMMA}, "scale"),
        ({"scale": 1.0, "gamma": 0.0}, "gamma"),
        ({"scale": 1.0, "gamma": 1.5}, "gamma"),
        ({"scale": 1.0, "gamma": "0.9"}, "gamma"),
    ],
)
def test_bad_scale_or_gamma_is_refused_by_name(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ProgressRewardWrapper(gym.make("CrowdCircle-v0"), **kwargs)


def test_step_before_reset_is_refused():
    env = ProgressRewardWrapper(gym.make("CrowdCircle-v0").unwrapped, scale=1.0, gamma=GAMMA)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)


def test_vec_wrapper_on_the_batched_env_equals_the_per_env_wrapper_over_whole_episodes():
    """ProgressRewardVecWrapper over SB3BatchedVecEnv against SB3's DummyVecEnv of
    ProgressRewardWrapper(gym.make(...)): same observations and dones, shaped rewards equal to
    float32 rounding, for 400 steps of 3 envs (episodes end and reset automatically)."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from crowdnav_env.vector import make_sb3_vec_env
    from rgl_agent.sb3.shaping import ProgressRewardVecWrapper

    n = 3
    batched = ProgressRewardVecWrapper(make_sb3_vec_env("CrowdCircle-v0", n, vec_env_cls="batched", monitor=False),
                                       scale=1.0, gamma=GAMMA)
    single = DummyVecEnv([lambda: ProgressRewardWrapper(gym.make("CrowdCircle-v0"), scale=1.0, gamma=GAMMA)] * n)
    batched.seed(7)
    single.seed(7)
    obs_b, obs_s = batched.reset(), single.reset()
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(400):
        actions = rng.integers(0, 81, size=n)
        batched.step_async(actions)
        single.step_async(actions)
        (obs_b, rew_b, done_b, info_b), (obs_s, rew_s, done_s, info_s) = batched.step_wait(), single.step_wait()
        for key in obs_s:
            np.testing.assert_array_equal(obs_b[key], obs_s[key])
        np.testing.assert_array_equal(done_b, done_s)
        np.testing.assert_allclose(rew_b, rew_s, rtol=1e-6, atol=1e-6)
        for b, s in zip(info_b, info_s):
            assert b["reward_terms"]["progress"] == pytest.approx(s["reward_terms"]["progress"], abs=1e-9)
        ends += int(done_s.sum())
    assert ends >= 3


def test_vec_wrapper_refuses_a_bad_scale_by_name():
    from crowdnav_env.vector import make_sb3_vec_env
    from rgl_agent.sb3.shaping import ProgressRewardVecWrapper

    with pytest.raises(ValueError, match="scale must be a finite number > 0"):
        ProgressRewardVecWrapper(make_sb3_vec_env("CrowdCircle-v0", 2, vec_env_cls="batched"), scale=0.0, gamma=GAMMA)
