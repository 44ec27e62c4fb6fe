"""Networks: shapes, the relation matrix, masking, zero humans, the shared-human fast path."""

from __future__ import annotations

import pytest
import torch
from gymnasium import spaces

from crowdnav_env import CrowdNavConfig
from crowdnav_env.observation import observation_space
from rgl_agent.nets import (
    MotionNetwork,
    MPRGLValueNetwork,
    RelationalGraph,
    RGLLinearValueNetwork,
    SARLValueNetwork,
    mlp,
)
from rgl_agent.policies import POLICY_CLASSES, PlanningPolicy

#: (method, obstacle_nodes) of every learned method of the registry, with obstacle nodes where it can have them
NETWORK_CASES = [(name, False) for name, cls in POLICY_CLASSES.items() if issubclass(cls, PlanningPolicy)] + [
    (name, True) for name, cls in POLICY_CLASSES.items()
    if issubclass(cls, PlanningPolicy) and cls.supports_obstacle_nodes]


def _state(m=3, k=4, n=5, seed=0):
    g = torch.Generator().manual_seed(seed)
    robot = torch.randn(m, k, 9, generator=g)
    robot[..., 4] = 0.3
    humans = torch.randn(m, n, 5, generator=g) * 2
    humans[..., 4] = 0.3
    return robot, humans, torch.ones(m, n)


def _nets():
    torch.manual_seed(0)
    return {"mp-rgl": MPRGLValueNetwork(), "rgl-linear": RGLLinearValueNetwork(), "lm-sarl": SARLValueNetwork()}


def test_layer_sizes_follow_the_reference():
    g = RelationalGraph(9, 5)
    assert [layer.out_features for layer in g.f_r if isinstance(layer, torch.nn.Linear)] == [64, 32]
    assert [layer.out_features for layer in g.f_h if isinstance(layer, torch.nn.Linear)] == [64, 32]
    assert g.w_a.shape == (32, 32) and len(g.w) == 2 and all(w.shape == (32, 32) for w in g.w)
    v = MPRGLValueNetwork()
    assert [layer.out_features for layer in v.head if isinstance(layer, torch.nn.Linear)] == [32, 100, 100, 1]
    p = MotionNetwork()
    assert [layer.out_features for layer in p.head if isinstance(layer, torch.nn.Linear)] == [64, 5]
    s = SARLValueNetwork()
    assert s.mlp1[0].in_features == 13 + 48
    assert [layer.out_features for layer in s.mlp1 if isinstance(layer, torch.nn.Linear)] == [150, 100]
    assert [layer.out_features for layer in s.mlp2 if isinstance(layer, torch.nn.Linear)] == [100, 50]
    assert [layer.out_features for layer in s.attention if isinstance(layer, torch.nn.Linear)] == [100, 100, 1]
    assert s.mlp3[0].in_features == 6 + 50
    assert [layer.out_features for layer in s.mlp3 if isinstance(layer, torch.nn.Linear)] == [150, 100, 100, 1]
    assert isinstance(mlp(3, [4, 5], last_relu=True)[-1], torch.nn.ReLU)


@pytest.mark.parametrize("name", ["mp-rgl", "rgl-linear", "lm-sarl"])
def test_value_shapes_single_and_batched(name):
    net = _nets()[name]
    robot, humans, mask = _state()
    values = net(robot, humans, mask)
    assert values.shape == (3, 4) and torch.isfinite(values).all()
    # batched == one state at a time
    for m in range(3):
        for k in range(4):
            one = net(robot[m : m + 1, k : k + 1], humans[m : m + 1], mask[m : m + 1])
            torch.testing.assert_close(one[0, 0], values[m, k], atol=1e-5, rtol=1e-5)
    info = net.explain(robot[:, 0], humans, mask)
    torch.testing.assert_close(info["value"], values[:, 0], atol=1e-5, rtol=1e-5)


def test_relation_rows_sum_to_one_and_padded_columns_are_zero():
    robot, humans, mask = _state()
    mask[1, 3:] = 0.0
    info = _nets()["mp-rgl"].explain(robot[:, 0], humans, mask)
    a = info["relation"]
    assert a.shape == (3, 6, 6)
    torch.testing.assert_close(a.sum(-1), torch.ones(3, 6))
    assert torch.all(a[1, :, 4:] == 0) and torch.all(a >= 0)
    _, a_motion = MotionNetwork()(robot[:, 0], humans, mask)
    torch.testing.assert_close(a_motion.sum(-1), torch.ones(3, 6))


def test_shared_human_fast_path_equals_the_plain_graph():
    torch.manual_seed(1)
    g = RelationalGraph(9, 5)
    robot, humans, mask = _state(m=4, k=7, n=4)
    mask[1, 2:] = 0.0
    mask[2] = 0.0
    fast = g.robot_row_shared(robot, humans, mask)
    plain = g(robot, humans[:, None], mask[:, None])[0][..., 0, :]
    torch.testing.assert_close(fast, plain, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("name", ["mp-rgl", "rgl-linear", "lm-sarl"])
def test_padded_humans_change_nothing(name):
    net = _nets()[name]
    robot, humans, mask = _state(n=3)
    garbage = torch.randn(3, 4, 5) * 10  # padded slots with arbitrary content
    padded_h = torch.cat([humans, garbage], dim=1)
    padded_m = torch.cat([mask, torch.zeros(3, 4)], dim=1)
    torch.testing.assert_close(net(robot, padded_h, padded_m), net(robot, humans, mask), atol=1e-5, rtol=1e-5)
    # the order of the padding does not matter either
    perm = torch.tensor([3, 0, 4, 1, 5, 6, 2])
    torch.testing.assert_close(
        net(robot, padded_h[:, perm], padded_m[:, perm]), net(robot, humans, mask), atol=1e-5, rtol=1e-5
    )


def test_motion_network_padded_humans_change_nothing():
    torch.manual_seed(0)
    net = MotionNetwork()
    robot, humans, mask = _state(n=3)
    padded_h = torch.cat([humans, torch.randn(3, 2, 5)], dim=1)
    padded_m = torch.cat([mask, torch.zeros(3, 2)], dim=1)
    out_p, _ = net(robot[:, 0], padded_h, padded_m)
    out, _ = net(robot[:, 0], humans, mask)
    assert out.shape == (3, 3, 5)
    torch.testing.assert_close(out_p[:, :3], out, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(out_p[:, 3:], padded_h[:, 3:])  # padding passes through untouched


@pytest.mark.parametrize("name", ["mp-rgl", "rgl-linear", "lm-sarl"])
def test_zero_real_humans_is_finite_and_ignores_the_padding(name):
    net = _nets()[name]
    robot, humans, _ = _state(n=2)
    empty = torch.zeros(3, 2)
    v1 = net(robot, humans, empty)
    v2 = net(robot, humans * 7 + 1, empty)
    assert torch.isfinite(v1).all()
    torch.testing.assert_close(v1, v2)
    info = net.explain(robot[:, 0], humans, empty)
    if "attention" in info:
        assert torch.all(info["attention"] == 0)
    else:
        torch.testing.assert_close(info["relation"][:, :, 0], torch.ones(3, 3))


def _policies_of_zero_and_one_slot(name: str, obstacle_nodes: bool, edge_slots: int):
    """Two policies of ``name`` with the same weights (one seed), for observations of 0 and of 1 human slot."""
    kw = {"obstacle_nodes": True} if obstacle_nodes else {}
    pair = [POLICY_CLASSES[name](observation_space(CrowdNavConfig(), slots, edge_slots if obstacle_nodes else 0),
                                 spaces.Discrete(81), seed=3, **kw) for slots in (0, 1)]
    one, zero = pair[1].state_dict(), pair[0].state_dict()
    assert one.keys() == zero.keys() and all(torch.equal(one[k], zero[k]) for k in one)
    return pair


@pytest.mark.parametrize("name, obstacle_nodes", NETWORK_CASES)
def test_zero_human_slots_give_the_values_relations_and_gradients_of_one_masked_slot(name, obstacle_nodes):
    """humans (M, 0, 5): the value network's values (M, K), its explanation (the relation matrix without the
    masked node's row and column; SARL's attention (M, 0)), f_P's prediction (M, 0, 5) and every parameter's
    gradient equal those of the same states with one masked slot of arbitrary content. A masked slot adds exact
    zeros, but to products of another size, which BLAS may sum in another order: equal to float32 rounding
    (bit for bit on this machine)."""
    zero, one = _policies_of_zero_and_one_slot(name, obstacle_nodes, edge_slots=4)
    robot, humans, _ = _state(n=1)
    masked = torch.zeros(3, 1)
    edges = robot[:, :1, :2].repeat(1, 4, 2) + torch.rand(3, 4, 4, generator=torch.Generator().manual_seed(2)) - 0.5
    edge_mask = torch.tensor([[1.0, 1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]])
    extra = (edges, edge_mask) if obstacle_nodes else ()
    v1 = one.value_net(robot, humans, masked, *extra)
    v0 = zero.value_net(robot, humans[:, :0], masked[:, :0], *extra)
    assert v0.shape == (3, 4)
    torch.testing.assert_close(v0, v1, rtol=1e-6, atol=1e-6)
    v0.sum().backward()
    v1.sum().backward()
    for (key, p0), p1 in zip(zero.value_net.named_parameters(), one.value_net.parameters()):
        torch.testing.assert_close(p0.grad, p1.grad, rtol=1e-5, atol=1e-7, msg=key)
    with torch.no_grad():
        e1 = one.value_net.explain(robot[:, 0], humans, masked, *extra)
        e0 = zero.value_net.explain(robot[:, 0], humans[:, :0], masked[:, :0], *extra)
    torch.testing.assert_close(e0["value"], e1["value"], rtol=1e-6, atol=1e-6)
    if "relation" in e1:
        kept = [0, *range(2, e1["relation"].shape[-1])]  # every node but the masked human (node 1)
        torch.testing.assert_close(e0["relation"], e1["relation"][:, kept][:, :, kept], rtol=1e-6, atol=1e-6)
    else:
        assert e0["attention"].shape == (3, 0)
    if one.motion_net is not None:
        with torch.no_grad():
            next0, a0 = zero.motion_net(robot[:, 0], humans[:, :0], masked[:, :0])
            _, a1 = one.motion_net(robot[:, 0], humans, masked)
        assert next0.shape == (3, 0, 5)
        torch.testing.assert_close(a0, a1[:, :1, :1], rtol=0, atol=0)  # the robot's weight on itself: 1


def test_sarl_attention_is_a_distribution_over_real_humans():
    torch.manual_seed(0)
    robot, humans, mask = _state()
    mask[0, 1] = 0.0
    w = SARLValueNetwork().explain(robot[:, 0], humans, mask)["attention"]
    assert w.shape == (3, 5)
    torch.testing.assert_close(w.sum(-1), torch.ones(3))
    assert w[0, 1] == 0.0


def test_value_nets_are_differentiable():
    for net in _nets().values():
        robot, humans, mask = _state()
        net(robot, humans, mask).sum().backward()
        grads = [p.grad for p in net.parameters()]
        assert all(g is not None and torch.isfinite(g).all() for g in grads)
