"""The fast paths of value networks with obstacle nodes against the modules' own forward: the NumPy
kernels (rgl_agent.lean_numpy, one observation's search) and the lean torch evaluator (rgl_agent.lean,
batches). Their exact masking (edges beyond the sensing range give bit for bit the path's values
without edges), their invariance to edge order, and the planner's actions on both paths against the
reference path on states recorded in two obstacle worlds, for randomly initialised (seeded)
obstacle-node networks of RGL-Linear and MP-RGL-Multistep.

Tolerances: the kernels compute the modules' function in float32 with another order of operations
(transposed relation matrix, other matrix-product blocking, NumPy's exp / atan2), so values agree to
float32 rounding, rtol 1e-5 (a few ulps of values of order 1 after four layers), not bit for bit."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import crowdnav_env  # noqa: F401  (registers the ids)
import rgl_agent
import rgl_agent.lean
from rgl_agent.lean_numpy import numpy_value
from rgl_agent.nets import MPRGLValueNetwork, RGLLinearValueNetwork, obstacle_nodes_of

NETS = [MPRGLValueNetwork, RGLLinearValueNetwork]
NODE_METHODS = ["rgl-linear", "mp-rgl-multistep"]
WORLDS = ["CrowdObstacles-v0", "CrowdDoorway-v0"]
M, K, E = 2, 6, 7
MAX_STEPS = 20
NORTH_FULL_SPEED = 1 + 5 * 4 + 4  # heading 4 (90 deg), the fastest of the 5 speeds


def _net(cls, init="xavier", seed=0):
    torch.manual_seed(seed)
    net = cls(obstacle_nodes=True).eval()
    net.graph.init_relation_weights(init)  # normal: std 1, large logits (the softmax's max shift matters)
    return net


def _states(n: int, seed: int = 0):
    """M nodes of K robot states within 2 m of the origin, n real humans, E edges within 4 m: some
    edges are within the 3 m sensing range of some states and not of others."""
    g = torch.Generator().manual_seed(seed)
    robot = 2.0 * torch.rand(M, K, 9, generator=g) - 1.0
    robot[..., 0:2] *= 2.0
    robot[..., 4], robot[..., 7] = 0.3, 1.0
    humans = 2.0 * torch.randn(M, max(n, 1), 5, generator=g)
    mask = torch.ones(M, max(n, 1)) if n else torch.zeros(M, 1)
    edges = 8.0 * torch.rand(E, 4, generator=g) - 4.0
    return robot, humans, mask, edges


def _module(net, robot, humans, mask, edges):
    with torch.no_grad():
        if edges is None:
            return net(robot, humans, mask)
        return net(robot, humans, mask, edges[None].expand(M, *edges.shape), torch.ones(M, edges.shape[0]))


@pytest.mark.parametrize("cls", NETS)
@pytest.mark.parametrize("init", ["xavier", "normal"])
@pytest.mark.parametrize("n", [0, 1, 5])
def test_obstacle_node_kernels_equal_the_modules_forward_to_float32_rounding(cls, init, n):
    net = _net(cls, init, seed=n)
    robot, humans, mask, edges = _states(n, seed=n)
    _, real = obstacle_nodes_of(robot, edges[None].expand(M, E, 4), torch.ones(M, E), net.obstacle_range)
    assert real.any() and not real.all()  # a mix of edges in and out of range
    got = numpy_value(net)(robot.numpy(), humans.numpy()[:, :n], edges.numpy())
    want = _module(net, robot, humans, mask, edges)
    assert got.shape == (M, K)
    np.testing.assert_allclose(got, want.numpy(), rtol=1e-5, atol=1e-6)
    assert np.abs(want.numpy() - _module(net, robot, humans, mask, None).numpy()).max() > 1e-4  # edges matter


@pytest.mark.parametrize("cls", NETS)
def test_edges_beyond_the_sensing_range_give_bit_for_bit_the_kernel_values_without_edges(cls):
    net = _net(cls)
    robot, humans, mask, edges = _states(4, seed=3)
    kernel = numpy_value(net)
    r, h = robot.numpy(), humans.numpy()
    none = kernel(r, h, None)
    np.testing.assert_array_equal(kernel(r, h, edges.numpy() + 50.0), none)
    np.testing.assert_array_equal(kernel(r, h, np.zeros((0, 4), np.float32)), none)
    # the module path without edges is the network's own path without obstacle nodes: equal to rounding
    np.testing.assert_allclose(none, _module(net, robot, humans, mask, None).numpy(), rtol=1e-5, atol=1e-6)
    # edges just beyond the range of every state add nothing either, next to edges in range
    near = edges.numpy()
    far = np.concatenate([near, near[:2] + 50.0])
    np.testing.assert_array_equal(kernel(r, h, far), kernel(r, h, near))


@pytest.mark.parametrize("cls", NETS)
def test_obstacle_node_kernel_values_do_not_depend_on_edge_order(cls):
    net = _net(cls, seed=5)
    robot, humans, _, edges = _states(5, seed=5)
    kernel = numpy_value(net)
    perm = np.random.default_rng(0).permutation(E)
    v = kernel(robot.numpy(), humans.numpy(), edges.numpy())
    np.testing.assert_allclose(kernel(robot.numpy(), humans.numpy(), edges.numpy()[perm]), v, rtol=0, atol=1e-6)


def test_obstacle_node_kernel_reads_in_place_weight_updates():
    net = _net(MPRGLValueNetwork, seed=7)
    robot, humans, mask, edges = _states(3, seed=7)
    kernel = numpy_value(net)
    with torch.no_grad():
        for p in net.graph.f_o.parameters():  # an optimiser step on f_o only
            p.mul_(1.5)
    assert kernel.refresh()
    got = kernel(robot.numpy(), humans.numpy(), edges.numpy())
    np.testing.assert_allclose(got, _module(net, robot, humans, mask, edges).numpy(), rtol=1e-5, atol=1e-6)


# ---------------------------------------------------------------------- the planner's NumPy search
def _policy(name: str, world: str):
    env = gym.make(world)
    return rgl_agent.make_policy(name, env.observation_space, env.action_space, seed=3, obstacle_nodes=True)


@pytest.fixture(scope="module", params=WORLDS)
def world_states(request) -> tuple[str, list[dict[str, np.ndarray]]]:
    """Observations of two seeded episodes of ``world`` (at most MAX_STEPS steps each), the robot
    driven by seeded actions: half of them north at full speed (towards the goal and the walls of
    both worlds, so that edges come within the sensing range), half uniformly random."""
    env = gym.make(request.param)
    rng = np.random.default_rng(0)
    out = []
    for seed in (0, 1):
        obs, _ = env.reset(seed=seed)
        for _ in range(MAX_STEPS):
            out.append(obs)
            action = NORTH_FULL_SPEED if rng.random() < 0.5 else int(rng.integers(81))
            obs, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                break
    env.close()
    return request.param, out


def _reference(policy, obs):
    robot, humans, mask = policy.observation_tensors(obs)
    edges, edge_mask = policy.obstacle_tensors(obs)
    return policy.planner.plan(robot, humans, mask, reference=True, obstacles=edges, obstacle_mask=edge_mask)


def _assert_same_plans(fast, ref) -> None:
    """The fast path's plan equals the reference's: the same actions and network calls, values to
    float32 rounding (the kernels sum in another order)."""
    torch.testing.assert_close(fast.action, ref.action, rtol=0, atol=0)
    torch.testing.assert_close(fast.plan_actions, ref.plan_actions, rtol=0, atol=0)
    torch.testing.assert_close(fast.action_values, ref.action_values, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(fast.planned_values, ref.planned_values, rtol=1e-5, atol=1e-5, equal_nan=True)
    assert fast.forward_calls == ref.forward_calls


@pytest.mark.parametrize("name", NODE_METHODS)
def test_numpy_search_with_obstacle_nodes_plans_the_reference_actions_on_recorded_states(name, world_states):
    world, observations = world_states
    policy = _policy(name, world)
    search = policy.planner._numpy_search()
    assert search is not None and search.value.obstacle_nodes  # the single observation goes through the kernel
    differs = 0
    for obs in observations:
        fast, ref = policy.plan(obs), _reference(policy, obs)
        _assert_same_plans(fast, ref)
        assert int(policy.predict(obs, deterministic=True)[0]) == int(ref.action[0])
        blind = policy.planner.plan(*policy.observation_tensors(obs), reference=True)  # no edges: no obstacle nodes
        differs += not torch.allclose(blind.action_values, ref.action_values, rtol=0, atol=1e-4)
    assert differs > len(observations) // 4  # the recorded states do put edges within the sensing range


# ---------------------------------------------------------------------- the lean torch path (batches)
@pytest.mark.parametrize("cls", NETS)
def test_lean_obstacle_value_equals_the_module_and_far_edges_give_bit_for_bit_its_values_without_edges(cls):
    net = _net(cls, seed=11)
    robot, humans, mask, edges = _states(4, seed=11)
    mask[1, 2:] = 0.0
    node_edges = torch.stack([edges, edges.flip(0)])  # (M, E, 4): each node its own edges (other order)
    edge_mask = torch.ones(M, E)
    edge_mask[0, :2] = 0.0  # padding rows
    robot[0, 0, 0:2] = 40.0  # a state far from every edge
    lean = rgl_agent.lean.lean_value(net)
    assert lean is not None and lean.obstacle_nodes
    with torch.inference_mode():
        got = lean(robot, humans, mask, node_edges, edge_mask)
        want = net(robot, humans, mask, node_edges, edge_mask)
        module_none = net(robot, humans, mask)
        none = lean(robot, humans, mask)
        far = lean(robot, humans, mask, node_edges + 50.0, edge_mask)
        padded = lean(robot, humans, mask, node_edges, torch.zeros(M, E))
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(none, module_none, rtol=1e-5, atol=1e-6)
    assert torch.equal(far, none) and torch.equal(padded, none)
    torch.testing.assert_close(got[0, 0], none[0, 0], rtol=1e-6, atol=1e-7)  # the far state: no edges, to rounding
    assert not torch.allclose(got, none, rtol=0, atol=1e-4)


@pytest.mark.parametrize("cls", NETS)
def test_lean_obstacle_value_does_not_depend_on_edge_order_or_padding_rows(cls):
    net = _net(cls, seed=13)
    robot, humans, mask, edges = _states(5, seed=13)
    node_edges, edge_mask = edges[None].expand(M, E, 4), torch.ones(M, E)
    perm = torch.randperm(E, generator=torch.Generator().manual_seed(0))
    extra = torch.cat([node_edges, torch.full((M, 3, 4), 0.25)], dim=1)  # garbage in padding rows
    extra_mask = torch.cat([edge_mask, torch.zeros(M, 3)], dim=1)
    lean = rgl_agent.lean.lean_value(net)
    with torch.inference_mode():
        v = lean(robot, humans, mask, node_edges, edge_mask)
        torch.testing.assert_close(lean(robot, humans, mask, node_edges[:, perm], edge_mask[:, perm]), v,
                                   rtol=0, atol=1e-6)
        torch.testing.assert_close(lean(robot, humans, mask, extra, extra_mask), v, rtol=0, atol=1e-6)


@pytest.mark.parametrize("name", NODE_METHODS)
def test_lean_batched_plans_with_obstacle_nodes_equal_the_reference_on_recorded_states(name, world_states):
    world, observations = world_states
    policy = _policy(name, world)
    batch = {k: np.stack([o[k] for o in observations]) for k in observations[0]}
    fast, ref = policy.plan(batch), _reference(policy, batch)
    _assert_same_plans(fast, ref)
