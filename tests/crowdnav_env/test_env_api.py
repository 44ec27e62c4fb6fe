"""API conformance: Gymnasium and SB3 checkers, registration, determinism, pickling."""

from __future__ import annotations

import pickle
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import crowdnav_env

VARIANTS = [
    {},
    {"action_type": "continuous"},
    {"kinematics": "unicycle"},
    {"kinematics": "unicycle", "action_type": "continuous"},
    {"human_num": 0},
    {"robot_visible": True, "human_policy": "orca_decentralized"},
    {"randomize_attributes": True, "nonstop_human": True},
]


@pytest.mark.parametrize("env_id", sorted(crowdnav_env.ENV_IDS))
@pytest.mark.parametrize("kwargs", VARIANTS, ids=lambda k: ",".join(f"{a}={b}" for a, b in k.items()) or "default")
def test_gymnasium_check_env(env_id, kwargs):
    env = gym.make(env_id, **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any checker warning is a failure
        gym_check_env(env.unwrapped, skip_render_check=True)


@pytest.mark.parametrize("env_id", sorted(crowdnav_env.ENV_IDS))
@pytest.mark.parametrize("action_type", ["discrete", "continuous"])
def test_sb3_check_env(env_id, action_type):
    env = gym.make(env_id, action_type=action_type)
    sb3_check_env(env, warn=True)


def test_make_without_import():
    code = "import gymnasium as gym; e = gym.make('crowdnav_env:CrowdCircle-v0'); print(e.reset(seed=1)[0]['robot'][1])"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "-4.0"


def test_register_is_idempotent():
    crowdnav_env.register_envs()
    crowdnav_env.register_envs()
    assert gym.spec("CrowdCircle-v0").kwargs == {"scenario": "circle_crossing"}


def test_benchmark_defaults():
    env = gym.make("CrowdCircle-v0").unwrapped
    c = env.config
    assert (c.human_num, c.time_step, c.time_limit, c.circle_radius) == (5, 0.25, 30.0, 4.0)
    assert (c.robot_visible, c.kinematics, c.human_policy, c.action_type) == (False, "holonomic", "orca", "discrete")
    assert c.max_steps == 120
    assert env.gamma_step == pytest.approx(0.974004, abs=1e-6)
    assert env.action_space == gym.spaces.Discrete(81)
    obs, _ = env.reset(seed=3)
    np.testing.assert_array_equal(obs["robot"], np.float32([0, -4, 0, 0, 0.3, 0, 4, 1, np.pi / 2]))


def rollout(env, seed: int, action_seed: int, max_steps: int = 400):
    """Whole episodes with seeded random actions: the list of (obs, reward, term, trunc, info)."""
    rng = np.random.default_rng(action_seed)
    env.action_space.seed(action_seed)
    out = [env.reset(seed=seed)]
    for _ in range(max_steps):
        if isinstance(env.action_space, gym.spaces.Discrete):
            a = int(rng.integers(env.action_space.n))
        else:
            a = env.action_space.sample()
        step = env.step(a)
        out.append(step)
        if step[2] or step[3]:
            break
    return out


def assert_same_rollout(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert len(x) == len(y)
        for u, v in zip(x, y):
            if isinstance(u, dict) and "robot" in u:
                for k in u:
                    np.testing.assert_array_equal(u[k], v[k])
            else:
                assert u == v


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"scenario": "square_crossing", "randomize_attributes": True},
        {"action_type": "continuous", "robot_visible": True},
    ],
)
def test_two_envs_same_seed_identical_episodes(kwargs):
    for seed in (0, 1, 2):
        a = rollout(gym.make("CrowdCircle-v0", **kwargs), seed, seed + 10)
        b = rollout(gym.make("CrowdCircle-v0", **kwargs), seed, seed + 10)
        assert_same_rollout(a, b)


def test_different_seeds_differ():
    a = gym.make("CrowdCircle-v0").reset(seed=0)[0]["humans"]
    b = gym.make("CrowdCircle-v0").reset(seed=1)[0]["humans"]
    assert not np.array_equal(a, b)


def test_reset_seed_determines_episode_regardless_of_history():
    env = gym.make("CrowdCircle-v0")
    first = rollout(env, 5, 0)
    rollout(env, 6, 1)
    again = rollout(env, 5, 0)
    assert_same_rollout(first, again)


def test_pickle_round_trip_mid_episode():
    env = gym.make("CrowdCircle-v0", robot_visible=True, nonstop_human=True)
    env.reset(seed=4)
    for _ in range(5):
        env.step(0)
    clone = pickle.loads(pickle.dumps(env))
    for t in range(30):
        a = (t * 7) % 81
        x, y = env.step(a), clone.step(a)
        np.testing.assert_array_equal(x[0]["humans"], y[0]["humans"])
        assert x[1:] == y[1:]
        if x[2] or x[3]:
            break


def test_step_before_reset_and_after_end_raise():
    env = crowdnav_env.gym_env.CrowdNavEnv(human_num=0)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)
    env.reset(seed=0)
    for _ in range(31):
        *_, term, trunc, info = env.step(25)
    assert term and info["event"] == "success"
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)


def test_rgb_array_frames():
    env = gym.make("CrowdCircle-v0", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 5  # not blank
    env.step(0)
    frame2 = env.render()
    assert frame2.shape == frame.shape and not np.array_equal(frame, frame2)
    env.close()


def test_rendering_does_not_change_episode():
    a = rollout(gym.make("CrowdCircle-v0", render_mode="rgb_array"), 2, 2, max_steps=10)
    b = rollout(gym.make("CrowdCircle-v0"), 2, 2, max_steps=10)
    assert_same_rollout(a, b)
