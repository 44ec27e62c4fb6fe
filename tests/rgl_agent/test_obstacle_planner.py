"""The planner's reward model in worlds with static obstacles: a candidate step whose swept robot disc
touches an obstacle edge is a collision, as in the env (crowdnav_env.sim), and every search path
(reference torch, lean torch, NumPy single observation) sees the same obstacles; worlds without
obstacles plan bit for bit as before."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import crowdnav_env  # noqa: F401  (registers the ids)
import rgl_agent
from crowdnav_env import HumanSpec, RobotSpec, Scenario
from rgl_agent.obstacle_reward import contact_gaps, obstacle_gaps
from rgl_agent.pretrained import available

MAX_STEPS = 25
SHIPPED = [n for n in ("rgl-linear", "mp-rgl-onestep", "mp-rgl-multistep") if available()[n]]
# a wall 0.5 m ahead of the robot (radius 0.3 m, v_pref 1 m/s, dt 0.25 s): full speed towards it
# ends in contact, half speed does not; the one human is far away
WALL = Scenario(
    robots=(RobotSpec((0.0, -0.5), (0.0, 4.0), np.pi / 2),),
    humans=(HumanSpec((5.0, -5.0), (5.0, -4.0), 0.3, 1.0),),
    segments=(((-6.0, 0.0), (6.0, 0.0)),),
)


def _record(env_id: str, name: str, seeds=(0, 1)) -> dict[str, np.ndarray]:
    """Observations of seeded episodes of the shipped ``name`` in ``env_id``, stacked into one batch."""
    env = gym.make(env_id)
    policy = rgl_agent.load_pretrained(name, seed=0, observation_space=env.observation_space)
    obs_list = []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        for _ in range(MAX_STEPS):
            obs_list.append(obs)
            obs, _, terminated, truncated, _ = env.step(policy.predict(obs, deterministic=True)[0])
            if terminated or truncated:
                break
    env.close()
    return {k: np.stack([o[k] for o in obs_list]) for k in obs_list[0]}


@pytest.fixture(scope="module")
def obstacle_states() -> dict[str, np.ndarray]:
    return _record("CrowdObstacles-v0", "mp-rgl-multistep")


def _policy(name: str, space, **kw):
    if kw:  # obstacle nodes: a fresh network (no shipped weights have them)
        return rgl_agent.make_policy(name, space, gym.spaces.Discrete(81), seed=2, **kw)
    return rgl_agent.load_pretrained(name, seed=0, observation_space=space)


def _tensors(batch):
    t = {k: torch.as_tensor(v) for k, v in batch.items()}
    if t["robot"].ndim == 1:
        t = {k: v[None] for k, v in t.items()}
    extra = {"obstacles": t["obstacles"], "obstacle_mask": t["obstacle_mask"]} if "obstacles" in t else {}
    return (t["robot"], t["humans"], t["mask"]), extra


def _both(policy, batch, **kw):
    """(the policy's own path: lean torch for a batch, NumPy for one observation; the reference path)."""
    args, extra = _tensors(batch)
    return policy.plan(batch, **kw), policy.planner.plan(*args, reference=True, **extra, **kw)


def _assert_same(fast, ref):
    torch.testing.assert_close(fast.action, ref.action, rtol=0, atol=0)
    torch.testing.assert_close(fast.plan_actions, ref.plan_actions, rtol=0, atol=0)
    torch.testing.assert_close(fast.action_values, ref.action_values, rtol=0, atol=1e-5)
    torch.testing.assert_close(fast.planned_values, ref.planned_values, rtol=0, atol=1e-5, equal_nan=True)
    assert fast.forward_calls == ref.forward_calls


def _singles(states, step):
    return [{k: v[i] for k, v in states.items()} for i in range(0, states["robot"].shape[0], step)]


def test_planner_reward_of_every_action_equals_the_env_reward_next_to_a_wall():
    env = gym.make("CrowdDoorway-v0", human_num=1)
    obs, _ = env.reset(options={"scenario": WALL})
    policy = rgl_agent.make_policy("rgl-linear", env.observation_space, env.action_space, seed=0)
    (robot, humans, mask), extra = _tensors(obs)
    e = policy.planner.expand(robot, humans, mask, (extra["obstacles"], extra["obstacle_mask"]))
    env_reward, env_gap, env_event = [], [], []
    for a in range(81):
        env.reset(options={"scenario": WALL})
        _, r, _, _, info = env.step(a)
        env_reward.append(r)
        env_gap.append(info["min_dist_obstacles"])
        env_event.append(info["event"])
    env_reward = np.array(env_reward, dtype=np.float32)
    collided = np.array([ev == "collision" for ev in env_event])
    assert 0 < collided.sum() < 81  # the wall stops some actions, not all
    np.testing.assert_array_equal(e.reward[0].numpy(), env_reward)
    np.testing.assert_array_equal(e.done[0].numpy(), collided)
    gaps = obstacle_gaps(robot[:, 0:2].numpy(), e.next_robot[..., 0:2].numpy(), robot[:, 4].numpy(),
                         extra["obstacles"].numpy(), extra["obstacle_mask"].numpy() > 0.5)
    np.testing.assert_allclose(gaps[0], env_gap, rtol=0, atol=1e-5)  # float32 observation vs the env's float64
    # without the obstacles the reward model sees no collision at all (the crowd is far away)
    blind = policy.planner.expand(robot, humans, mask)
    assert not blind.done.any()
    env.close()


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_planners_in_an_obstacle_world_agree_on_every_path(name, obstacle_states):
    policy = _policy(name, gym.make("CrowdObstacles-v0").observation_space)
    batch = {k: v[::3] for k, v in obstacle_states.items()}
    fast, ref = _both(policy, batch)
    _assert_same(fast, ref)
    assert policy.planner._numpy_search() is not None
    for one in _singles(obstacle_states, 7):
        _assert_same(*_both(policy, one))
        _assert_same(*_both(policy, one, depth=3, width=2))


def test_recorded_obstacle_states_have_candidate_steps_into_obstacles(obstacle_states):
    policy = _policy("rgl-linear", gym.make("CrowdObstacles-v0").observation_space)
    (robot, humans, mask), extra = _tensors(obstacle_states)
    with_edges = policy.planner.expand(robot, humans, mask, (extra["obstacles"], extra["obstacle_mask"]))
    blind = policy.planner.expand(robot, humans, mask)
    assert (with_edges.done & ~blind.done).any()  # the equivalence tests above exercise obstacle collisions


@pytest.mark.parametrize("name", ["rgl-linear", "mp-rgl-multistep", "mp-rgl-rc"])
def test_obstacle_node_planners_agree_on_every_path(name, obstacle_states):
    policy = _policy(name, gym.make("CrowdObstacles-v0").observation_space, obstacle_nodes=True)
    # the NumPy search's value kernels and the lean torch path read obstacle nodes (f_P of mp-rgl-rc has
    # no NumPy kernel)
    assert (policy.planner._numpy_search() is None) == (name == "mp-rgl-rc")
    assert policy.planner._lean_evaluators()[0].obstacle_nodes
    _assert_same(*_both(policy, {k: v[::4] for k, v in obstacle_states.items()}))
    for one in _singles(obstacle_states, 11):
        _assert_same(*_both(policy, one, depth=2, width=3))


@pytest.mark.parametrize("kw", [{}, {"obstacle_nodes": True}])
def test_each_observation_of_a_batch_plans_with_its_own_obstacles(kw, obstacle_states):
    policy = _policy("mp-rgl-multistep", gym.make("CrowdObstacles-v0").observation_space, **kw)
    batch = {k: v[::6] for k, v in obstacle_states.items()}
    batch["obstacles"] = batch["obstacles"][::-1].copy()  # other edges per row than the recorded ones
    batch["obstacle_mask"] = batch["obstacle_mask"][::-1].copy()
    args, extra = _tensors(batch)
    together = policy.planner.plan(*args, reference=True, depth=3, width=2, **extra)
    for i, one in enumerate(_singles(batch, 1)):
        a, e = _tensors(one)
        alone = policy.planner.plan(*a, reference=True, depth=3, width=2, **e)
        assert torch.equal(together.plan_actions[i], alone.plan_actions[0])
        torch.testing.assert_close(together.planned_values[i], alone.planned_values[0], rtol=0, atol=1e-5,
                                   equal_nan=True)


@pytest.mark.parametrize("name", SHIPPED)
def test_all_padding_obstacles_plan_bit_for_bit_as_a_world_without_obstacles(name):
    states = _record("CrowdCircle-v0", name, seeds=(0,))
    space = gym.make("CrowdObstacles-v0").observation_space
    policy = _policy(name, space)
    slots = space["obstacles"].shape[0]
    padded = {**states, "obstacles": np.full((len(states["robot"]), slots, 4), 0.1, np.float32),
              "obstacle_mask": np.zeros((len(states["robot"]), slots), np.float32)}
    for reference in (False, True):
        a, _ = _tensors(states)
        b, extra = _tensors(padded)
        none = policy.planner.plan(*a, reference=reference, depth=2, width=2)
        pad = policy.planner.plan(*b, reference=reference, depth=2, width=2, **extra)
        assert torch.equal(none.action, pad.action) and torch.equal(none.plan_actions, pad.plan_actions)
        assert torch.equal(none.action_values, pad.action_values)
        assert torch.equal(none.planned_values.nan_to_num(), pad.planned_values.nan_to_num())
    for i in range(0, len(states["robot"]), 5):
        one = {k: v[i] for k, v in states.items()}
        one_padded = {k: v[i] for k, v in padded.items()}
        assert policy.planner.plan_one(*one.values()) == policy.planner.plan_one(*one_padded.values())
        a, _ = _tensors(one)
        b, extra = _tensors(one_padded)
        none, pad = policy.planner.plan(*a), policy.planner.plan(*b, **extra)
        assert torch.equal(none.action_values, pad.action_values)


@pytest.mark.parametrize("name", ["rgl-linear", "mp-rgl-multistep", "mp-rgl-rc"])
def test_all_padding_obstacles_plan_with_obstacle_nodes_bit_for_bit_as_none(name, obstacle_states):
    """Obstacle-node value graphs: a batch whose edge slots are all padding (the planner drops them all,
    leaving zero edge slots) plans as without obstacles on the reference and the lean torch paths, and one
    observation on the policy's own path (the NumPy search where it has one)."""
    policy = _policy(name, gym.make("CrowdObstacles-v0").observation_space, obstacle_nodes=True)
    states = {k: v[::4] for k, v in obstacle_states.items() if k not in ("obstacles", "obstacle_mask")}
    padded = {**states, "obstacles": np.full((len(states["robot"]), 3, 4), 0.1, np.float32),
              "obstacle_mask": np.zeros((len(states["robot"]), 3), np.float32)}
    (a, _), (b, extra) = _tensors(states), _tensors(padded)
    for reference in (False, True):
        none = policy.planner.plan(*a, reference=reference)
        pad = policy.planner.plan(*b, reference=reference, **extra)
        assert torch.equal(none.action, pad.action) and torch.equal(none.action_values, pad.action_values)
    for one, one_padded in zip(_singles(states, 3), _singles(padded, 3)):
        none, pad = policy.plan(one), policy.plan(one_padded)
        assert torch.equal(none.action, pad.action) and torch.equal(none.action_values, pad.action_values)


def test_obstacles_without_their_mask_are_refused(obstacle_states):
    policy = _policy("rgl-linear", gym.make("CrowdObstacles-v0").observation_space)
    (robot, humans, mask), extra = _tensors(obstacle_states)
    with pytest.raises(ValueError, match="obstacles and obstacle_mask must be given together"):
        policy.planner.plan(robot, humans, mask, obstacles=extra["obstacles"])


def test_contact_gaps_equal_the_exact_gaps_wherever_a_step_touches_an_edge(obstacle_states):
    policy = _policy("rgl-linear", gym.make("CrowdObstacles-v0").observation_space)
    (robot, humans, mask), extra = _tensors(obstacle_states)
    e = policy.planner.expand(robot, humans, mask)
    args = (robot[:, 0:2].numpy(), e.next_robot[..., 0:2].numpy(), robot[:, 4].numpy(), extra["obstacles"].numpy(),
            extra["obstacle_mask"].numpy() > 0.5)
    exact, fast = obstacle_gaps(*args), contact_gaps(*args)
    hit = exact < 0.0
    assert hit.any() and np.array_equal(fast < 0.0, hit)
    np.testing.assert_array_equal(fast[hit], exact[hit])
