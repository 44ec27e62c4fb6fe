"""SB3 weights shipped as safetensors: they load without unpickling and act like the model saved."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import PPO

import crowdnav_env  # noqa: F401  (registers the ids)
from rgl_agent import load_pretrained
from rgl_agent.sb3.policy import load_sb3_weights, save_sb3_weights
from rgl_agent.sb3.train import SB3TrainConfig, algo_kwargs, policy_kwargs


@pytest.fixture
def no_unpickling(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("something was unpickled")

    monkeypatch.setattr(pickle, "loads", refuse)
    monkeypatch.setattr(pickle, "load", refuse)


def test_saved_weights_reload_to_identical_actions_without_unpickling(tmp_path, no_unpickling):
    config = SB3TrainConfig(algo="ppo", extractor="rgl", seed=3, total_steps=64,
                            algo_kwargs={"n_steps": 64, "batch_size": 32})
    env = gym.make(config.env_id, **config.env_kwargs)
    model = PPO("MultiInputPolicy", env, policy_kwargs=policy_kwargs(config), seed=3, device="cpu",
                **algo_kwargs(config))
    save_sb3_weights(model, config, tmp_path / "w.safetensors")
    loaded = load_sb3_weights(tmp_path / "w.safetensors")
    obs = [env.reset(seed=s)[0] for s in range(1000, 1008)]
    batch = {k: np.stack([o[k] for o in obs]) for k in obs[0]}
    assert np.array_equal(loaded.predict(batch)[0], model.predict(batch, deterministic=True)[0])


def test_the_shipped_ppo_rgl_acts_at_any_crowd_size(no_unpickling):
    from crowdnav_env.observation import observation_slots, observation_space

    for human_num in (0, 5, 10):
        cfg = crowdnav_env.CrowdNavConfig(human_num=human_num)
        space = observation_space(cfg, observation_slots(human_num, 1))
        policy = load_pretrained("ppo-rgl", seed=0, observation_space=space)
        env = gym.make("CrowdCircle-v0", human_num=human_num)
        obs, _ = env.reset(seed=1000)
        action, _ = policy.predict(obs)
        assert env.action_space.contains(int(action))


def test_a_file_without_the_sb3_metadata_is_refused(tmp_path):
    import torch
    from safetensors.torch import save_file

    save_file({"w": torch.zeros(2)}, str(tmp_path / "x.safetensors"))
    with pytest.raises(ValueError, match="not an SB3 weights file"):
        load_sb3_weights(tmp_path / "x.safetensors")
