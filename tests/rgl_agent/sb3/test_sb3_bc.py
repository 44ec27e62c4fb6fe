"""Behaviour cloning: ORCA's velocity mapped to each action space, then the actor's likelihood rises."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import DQN, PPO, SAC

import crowdnav_env
from rgl_agent.policies import ORCAPolicy
from rgl_agent.sb3 import RelationalGraphExtractor, collect_demonstrations, pretrain
from rgl_agent.sb3.bc import DEMO_SAFETY_MARGIN

GAMMA = 0.974004


def _orca(env):
    return ORCAPolicy(env.observation_space, env.action_space, config=env.unwrapped.config,
                      safety_margin=DEMO_SAFETY_MARGIN)


def test_discrete_labels_are_the_nearest_of_the_81_actions_to_the_orca_velocity():
    demos = collect_demonstrations(lambda: gym.make("CrowdCircle-v0"), 3, seed=0, gamma=GAMMA)
    env = gym.make("CrowdCircle-v0")
    orca, table = _orca(env), crowdnav_env.action_table("holonomic", 1.0)
    assert demos.kept >= 1 and demos.actions.dtype == np.int64 and len(demos) == demos.returns.shape[0]
    for i in range(0, len(demos), 7):
        o = {k: v[i].astype(np.float64) for k, v in demos.observations.items()}
        v = orca.orca_velocity(o["robot"], o["humans"], o["mask"])
        assert demos.actions[i] == int(np.argmin(((table - v) ** 2).sum(axis=1)))


def test_continuous_labels_are_the_orca_velocity_over_v_pref_and_returns_discount_the_rewards():
    demos = collect_demonstrations(lambda: gym.make("CrowdCircle-v0", action_type="continuous"), 2, seed=1, gamma=GAMMA)
    env = gym.make("CrowdCircle-v0", action_type="continuous")
    orca = _orca(env)
    for i in range(0, len(demos), 5):
        o = {k: v[i].astype(np.float64) for k, v in demos.observations.items()}
        np.testing.assert_allclose(demos.actions[i], orca.orca_velocity(o["robot"], o["humans"], o["mask"]), atol=1e-6)
    # kept episodes end in success: the last return of each is the +1 (no discomfort on the last step)
    ends = np.flatnonzero(np.isclose(demos.returns, 1.0))
    assert len(ends) >= demos.kept
    assert demos.returns[0] == pytest.approx(GAMMA ** (np.argmax(np.isclose(demos.returns, 1.0))), abs=0.05)


@pytest.mark.parametrize(("algo", "action_type"), [(PPO, "discrete"), (DQN, "discrete"), (SAC, "continuous")])
def test_pretraining_raises_the_likelihood_of_the_demonstrated_actions(algo, action_type):
    def make():
        return gym.make("CrowdCircle-v0", action_type=action_type)
    demos = collect_demonstrations(make, 4, seed=2, gamma=GAMMA)
    kwargs = {"n_steps": 16, "batch_size": 16} if algo is PPO else {"buffer_size": 100}
    model = algo("MultiInputPolicy", make(), seed=0, device="cpu",
                 policy_kwargs={"features_extractor_class": RelationalGraphExtractor}, **kwargs)
    if action_type == "discrete":
        before = np.mean(model.predict(demos.observations, deterministic=True)[0] == demos.actions)
    losses = pretrain(model, demos, epochs=40, batch_size=64, seed=0)
    assert len(losses) == 40 and losses[-1] < 0.7 * losses[0]
    if action_type == "discrete":
        after = np.mean(model.predict(demos.observations, deterministic=True)[0] == demos.actions)
        assert after > max(0.25, 20 * before)  # from chance (1/81) to a quarter of exact matches
    if algo is DQN:
        for p, q in zip(model.q_net.parameters(), model.q_net_target.parameters()):
            assert torch.equal(p, q)


def test_bad_episode_count_is_refused():
    with pytest.raises(ValueError, match="episodes"):
        collect_demonstrations(lambda: gym.make("CrowdCircle-v0"), 0, seed=0, gamma=GAMMA)
