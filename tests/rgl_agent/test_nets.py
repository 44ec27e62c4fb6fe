"""Networks: shapes, the relation matrix, masking, zero humans, the shared-human fast path."""

from __future__ import annotations

import pytest
import torch

from rgl_agent.nets import (
    MotionNetwork,
    MPRGLValueNetwork,
    RelationalGraph,
    RGLLinearValueNetwork,
    SARLValueNetwork,
    mlp,
)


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
