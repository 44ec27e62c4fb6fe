"""The lean planner path (rgl_agent.lean, inference mode) against the reference path (the
modules' own forward), on states recorded from seeded CrowdCircle-v0 episodes of every shipped
method: the same actions exactly, values within 1e-5, the same forward-call count."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import crowdnav_env
import rgl_agent
from rgl_agent.lean import LeanMLP, mlp_layers, node_padding
from rgl_agent.nets import MotionNetwork, MPRGLValueNetwork, mlp
from rgl_agent.pretrained import PRETRAINED_NAMES

PLANNERS = [n for n in PRETRAINED_NAMES if n != "orca"]
EPISODE_SEEDS = (0, 1)
MAX_STEPS = 30


@pytest.fixture(scope="module")
def recorded_states() -> dict[str, np.ndarray]:
    """Observations of two seeded episodes (at most MAX_STEPS steps) driven by each of the five
    shipped methods, stacked into one batch."""
    obs_list = []
    for name in PRETRAINED_NAMES:
        policy = rgl_agent.load_pretrained(name, seed=None if name == "orca" else 0)
        action_type = "continuous" if name == "orca" else "discrete"
        env = gym.make("CrowdCircle-v0", action_type=action_type)
        for seed in EPISODE_SEEDS:
            obs, _ = env.reset(seed=seed)
            for _ in range(MAX_STEPS):
                obs_list.append(obs)
                action, _ = policy.predict(obs, deterministic=True)
                obs, _, terminated, truncated, _ = env.step(action)
                if terminated or truncated:
                    break
        env.close()
    return {k: np.stack([o[k] for o in obs_list]) for k in ("robot", "humans", "mask")}


@pytest.fixture(scope="module")
def policies():
    return {name: rgl_agent.load_pretrained(name, seed=0) for name in PLANNERS}


def _both(policy, batch, **kw):
    lean = policy.plan(batch, **kw)
    ref = policy.planner.plan(*policy.observation_tensors(batch), reference=True, **kw)
    return lean, ref


def _assert_same(lean, ref):
    torch.testing.assert_close(lean.action, ref.action, rtol=0, atol=0)
    torch.testing.assert_close(lean.plan_actions, ref.plan_actions, rtol=0, atol=0)
    torch.testing.assert_close(lean.action_values, ref.action_values, rtol=0, atol=1e-5)
    torch.testing.assert_close(lean.planned_values, ref.planned_values, rtol=0, atol=1e-5, equal_nan=True)
    torch.testing.assert_close(lean.predicted_humans, ref.predicted_humans, rtol=0, atol=1e-5)
    assert lean.forward_calls == ref.forward_calls


def test_recorded_states_cover_several_episodes(recorded_states):
    assert recorded_states["robot"].shape[0] >= 5 * len(EPISODE_SEEDS) * 5
    assert recorded_states["humans"].shape[1:] == (5, 5)


@pytest.mark.parametrize("name", PLANNERS)
def test_lean_batched_plan_equals_reference_on_recorded_states(name, policies, recorded_states):
    _assert_same(*_both(policies[name], recorded_states))


@pytest.mark.parametrize("name", PLANNERS)
def test_lean_single_observation_plans_equal_reference(name, policies, recorded_states):
    policy = policies[name]
    for i in range(0, recorded_states["robot"].shape[0], 7):
        one = {k: v[i] for k, v in recorded_states.items()}
        _assert_same(*_both(policy, one))
        ref_action = policy.planner.plan(*policy.observation_tensors(one), reference=True).action
        assert int(policy.predict(one, deterministic=True)[0]) == int(ref_action[0])


@pytest.mark.parametrize("name", PLANNERS)
def test_lean_plan_equals_reference_with_padded_slots(name, policies, recorded_states):
    padded = {k: v[::3].copy() for k, v in recorded_states.items()}
    padded["mask"][:, 3:] = 0.0
    padded["humans"][:, 3:] = [7.0, -7.0, 3.0, 3.0, 0.9]  # garbage in padded slots changes nothing
    _assert_same(*_both(policies[name], padded))


@pytest.mark.parametrize("name", ["mp-rgl-onestep", "mp-rgl-multistep"])
def test_lean_plan_equals_reference_for_deeper_and_wider_searches(name, policies, recorded_states):
    few = {k: v[::11] for k, v in recorded_states.items()}
    _assert_same(*_both(policies[name], few, depth=3, width=3))
    _assert_same(*_both(policies[name], few, depth=2, width=81))


def test_lean_plan_equals_reference_with_no_real_human(policies, recorded_states):
    empty = {k: v[:4].copy() for k, v in recorded_states.items()}
    empty["mask"][:] = 0.0
    for policy in policies.values():
        _assert_same(*_both(policy, empty))


def test_lean_kernels_equal_the_modules_forward():
    torch.manual_seed(3)
    value, motion = MPRGLValueNetwork(), MotionNetwork()
    planner = rgl_agent.Planner(value, rgl_agent.LearnedModel(motion, "holonomic", 0.25),
                                crowdnav_env.RewardFunction.from_config(crowdnav_env.CrowdNavConfig()),
                                crowdnav_env.action_table("holonomic", 1.0), 0.97)
    lean_v, lean_m = planner._lean_evaluators()
    robot, humans = torch.randn(3, 7, 9), torch.randn(3, 4, 5)
    mask = torch.tensor([[1.0, 1.0, 1.0, 1.0], [1.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 0.0]])
    with torch.inference_mode():
        pad = node_padding(mask)
        torch.testing.assert_close(lean_v(robot, humans, pad), value(robot, humans, mask), rtol=0, atol=1e-5)
        torch.testing.assert_close(lean_m(robot[:, 0], humans, mask, pad), motion(robot[:, 0], humans, mask)[0],
                                   rtol=0, atol=1e-5)
        assert node_padding(torch.ones(2, 3)) is None


def test_lean_mlp_reads_the_current_weights_and_rejects_other_layers():
    torch.manual_seed(0)
    seq = mlp(4, [8, 3], last_relu=True)
    lean = LeanMLP(seq)
    x = torch.randn(5, 4)
    with torch.no_grad():
        seq[0].weight.mul_(2.0)  # an in-place update, as an optimiser step makes
        torch.testing.assert_close(lean(x.clone()), seq(x), rtol=0, atol=0)
    assert [relu for _, relu in mlp_layers(seq)] == [True, True]
    with pytest.raises(ValueError, match="Linear layers"):
        mlp_layers(torch.nn.Sequential(torch.nn.Linear(2, 2), torch.nn.Tanh()))


def test_reference_flag_is_validated(policies):
    planner = policies["rgl-linear"].planner
    with pytest.raises(TypeError, match="reference must be True or False"):
        planner.plan(torch.zeros(1, 9), torch.zeros(1, 5, 5), torch.ones(1, 5), reference="yes")
