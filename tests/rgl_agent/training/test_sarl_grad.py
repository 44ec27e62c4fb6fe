"""LM-SARL's hand-written training gradients equal autograd's (float32 rounding)."""

from __future__ import annotations

import pytest
import torch

from rgl_agent.nets import MotionNetwork, MPRGLValueNetwork, SARLValueNetwork
from rgl_agent.training.sarl_grad import SARLGradients, can_hand_differentiate


def _batch(b: int, n: int, seed: int):
    g = torch.Generator().manual_seed(seed)
    robot = torch.randn(b, 9, generator=g)
    robot[:, 4] = 0.3  # radius
    robot[:, 7] = 1.0  # v_pref
    humans = torch.randn(b, n, 5, generator=g) * 2.0
    humans[..., 4] = 0.3
    mask = torch.ones(b, n)
    mask[2, 1:] = 0  # one real human
    mask[5] = 0  # no human
    mask[7, -2:] = 0
    return robot, humans, mask, torch.randn(b, generator=g)


@pytest.mark.parametrize("with_local_map", [True, False])
def test_sarl_hand_written_losses_and_gradients_equal_autograd(with_local_map):
    torch.manual_seed(0)
    net = SARLValueNetwork(with_local_map=with_local_map)
    robot, humans, mask, target = _batch(12, 5, 1)
    v = net(robot[:, None], humans, mask)[:, 0]
    want_loss = ((v - target) ** 2).mean()
    net.zero_grad(set_to_none=True)
    want_loss.backward()
    want = [p.grad.clone() for p in net.parameters()]
    net.zero_grad(set_to_none=True)
    loss_v, loss_m = SARLGradients(net).loss_and_grad(robot, humans, mask, target)
    torch.testing.assert_close(loss_v, want_loss.detach())
    assert float(loss_m) == 0.0
    got = [p.grad for p in net.parameters()]
    assert len(got) == len(want) == 22  # mlp1 4, mlp2 4, attention 6, mlp3 8
    for name, g_got, g_want in zip([k for k, _ in net.named_parameters()], got, want):
        assert g_got is not None and g_got.shape == g_want.shape, name
        torch.testing.assert_close(g_got, g_want, rtol=1e-4, atol=1e-6, msg=name)


def test_only_lm_sarl_value_networks_without_a_motion_network_are_hand_differentiated():
    assert can_hand_differentiate(SARLValueNetwork(), None)
    assert not can_hand_differentiate(SARLValueNetwork(), MotionNetwork())
    assert not can_hand_differentiate(MPRGLValueNetwork(), None)
    with pytest.raises(ValueError, match="got MPRGLValueNetwork"):
        SARLGradients(MPRGLValueNetwork())
