"""The updater (:class:`rgl_agent.training.updates.Updater`) on states with zero human slots: every
method's update path (eager autograd, the hand-written one, with and without obstacle nodes) steps as
on the same states with one masked slot."""

from __future__ import annotations

import pytest
import torch
from gymnasium import spaces

from crowdnav_env import CrowdNavConfig
from crowdnav_env.observation import observation_space
from rgl_agent.policies import POLICY_CLASSES, make_policy
from rgl_agent.training import ReplayMemory, TrainConfig
from rgl_agent.training.config import METHODS
from rgl_agent.training.updates import Updater

B, E = 12, 6  # states, edge slots
#: (method, obstacle_nodes) of every trained method, with obstacle nodes where it can have them
CASES = [(m, False) for m in METHODS] + [(m, True) for m in METHODS if POLICY_CLASSES[m].supports_obstacle_nodes]


def _minibatch():
    """B states with one human slot (masked, arbitrary content) and E edge slots within 1 m of the robot,
    each state with its own number of real edges (0 to E)."""
    g = torch.Generator().manual_seed(3)
    robot = torch.randn(B, 9, generator=g)
    robot[:, 4], robot[:, 7] = 0.3, 1.0
    humans, next_humans = torch.randn(B, 1, 5, generator=g), torch.randn(B, 1, 5, generator=g)
    target = torch.randn(B, generator=g)
    edges = robot[:, None, :2].repeat(1, E, 2) + torch.rand(B, E, 4, generator=g) * 2.0 - 1.0
    edge_mask = (torch.arange(E)[None] < torch.randint(0, E + 1, (B,), generator=g)[:, None]).float()
    return robot, humans, torch.zeros(B, 1), target, next_humans, (edges, edge_mask)


def _three_steps(method: str, obstacle_nodes: bool, fused: bool, slots: int):
    """(losses of three updates, the policy's weights after them) on the minibatch cut to ``slots`` human slots."""
    robot, humans, mask, target, next_humans, obstacles = _minibatch()
    edge_slots = E if obstacle_nodes else 0
    kw = {"obstacle_nodes": True} if obstacle_nodes else {}
    policy = make_policy(method, observation_space(CrowdNavConfig(), slots, edge_slots), spaces.Discrete(81), seed=0,
                         **kw)
    config = TrainConfig(method=method, obstacle_nodes=obstacle_nodes, fused_update=fused)
    updater = Updater(policy, ReplayMemory(8, slots, edge_slots), config)
    assert (updater.fused is not None) == fused
    losses = [torch.stack(updater.step(robot, humans[:, :slots], mask[:, :slots], target,
                                       next_humans[:, :slots], obstacles if obstacle_nodes else None))
              for _ in range(3)]
    return torch.stack(losses), policy.state_dict()


@pytest.mark.parametrize("fused", [False, True])
@pytest.mark.parametrize("method, obstacle_nodes", CASES)
def test_updates_on_zero_human_slots_step_as_on_one_masked_slot(method, obstacle_nodes, fused):
    """Three Adam steps on a minibatch with 0 human slots give the losses and weights of the same minibatch
    with one masked slot, to float32 rounding (the masked slot adds exact zeros, to sums of another
    length). Zero-width shape buckets: tests/rgl_agent/training/test_bucketed_update.py."""
    losses0, weights0 = _three_steps(method, obstacle_nodes, fused, slots=0)
    losses1, weights1 = _three_steps(method, obstacle_nodes, fused, slots=1)
    torch.testing.assert_close(losses0, losses1, rtol=1e-5, atol=1e-7)
    assert weights0.keys() == weights1.keys()
    for k in weights0:
        torch.testing.assert_close(weights0[k], weights1[k], rtol=1e-5, atol=1e-6, msg=k)
