"""Hand-written training gradients of LM-SARL's value network (:class:`~rgl_agent.nets.SARLValueNetwork`).

The eager update differentiates the network's forward with autograd (about 90 autograd nodes
per update at batch 100). :class:`SARLGradients` runs the same forward without an autograd graph,
keeping the activations, then writes every gradient out: linear layers as ``g^T x`` (weights),
``sum g`` (biases) and ``g W`` (inputs, skipped for the first layer, whose input, the features,
has no parameters), ReLU gradients with ``threshold_backward``, the masked softmax as
``w (g - sum w g)``, the masked mean as the broadcast ``g / count``.

One product is split: the attention MLP's first layer reads ``[e_i, mean_j e_j]`` for every
human i, and the mean is the same for all humans of a sample, so ``[e_i, e_m] W^T`` is computed
as ``e_i W_e^T + e_m W_m^T`` with the second term once per sample (B rows instead of B N) in the
forward and in both gradients: about a tenth of the update's multiply-adds. The function is the
same; the sums are grouped differently, so values equal autograd's to float32 rounding
(``tests/rgl_agent/training/test_sarl_grad.py``), not bit for bit.
"""

from __future__ import annotations

import torch
from torch import nn

from ..features import SELF_DIM, local_map, robot_frame_features
from ..nets import SARLValueNetwork, masked_softmax

__all__ = ["SARLGradients", "can_hand_differentiate"]

_relu_grad = torch.ops.aten.threshold_backward.default  # grad * (out > 0): one kernel, no bool temporaries


def _layers(seq: nn.Sequential) -> list[tuple[nn.Linear, bool]] | None:
    """[(Linear, followed by a ReLU)] of a Linear/ReLU sequence, or None for any other layer."""
    out: list[tuple[nn.Linear, bool]] = []
    for m in seq:
        if isinstance(m, nn.Linear):
            out.append((m, False))
        elif isinstance(m, nn.ReLU) and out and not out[-1][1]:
            out[-1] = (out[-1][0], True)
        else:
            return None
    return out


def can_hand_differentiate(value_net: nn.Module, motion_net: nn.Module | None) -> bool:
    """True for LM-SARL's value network alone (no motion network) made of plain Linear/ReLU MLPs
    whose value head ends in one linear output."""
    if not isinstance(value_net, SARLValueNetwork) or motion_net is not None:
        return False
    seqs = (value_net.mlp1, value_net.mlp2, value_net.attention, value_net.mlp3)
    layers = [_layers(s) for s in seqs]
    if any(ls is None or not ls for ls in layers):
        return False
    attention_first = layers[2][0][0]
    return (attention_first.in_features == 2 * layers[0][-1][0].out_features
            and layers[2][-1][0].out_features == 1 and not layers[2][-1][1]
            and layers[3][-1][0].out_features == 1 and not layers[3][-1][1])


def _mlp_forward(layers: list[tuple[nn.Linear, bool]], x: torch.Tensor) -> list[torch.Tensor]:
    """[input, output of each layer (after its ReLU where it has one)]; x (R, in) -> (R, out)."""
    acts = [x]
    for lin, relu in layers:
        y = torch.addmm(lin.bias, acts[-1], lin.weight.t())
        acts.append(y.relu_() if relu else y)
    return acts


def _mlp_backward(layers: list[tuple[nn.Linear, bool]], acts: list[torch.Tensor], g: torch.Tensor,
                  input_grad: bool = True) -> torch.Tensor | None:
    """Sets every layer's weight and bias gradient from g = dLoss/d(last output) (R, out);
    returns dLoss/d(input) (R, in), or None without ``input_grad``."""
    for i in range(len(layers) - 1, -1, -1):
        lin, relu = layers[i]
        if relu:
            g = _relu_grad(g, acts[i + 1], 0.0)
        lin.weight.grad = g.t() @ acts[i]
        lin.bias.grad = g.sum(0)
        if i > 0 or input_grad:
            g = g @ lin.weight
    return g if input_grad else None


class SARLGradients:
    """The losses and hand-written gradients of one LM-SARL update (see the module docstring).

    ``optimizer_params()`` is the value network's own ``parameters()``; :meth:`loss_and_grad`
    sets their ``.grad``. The interface is :class:`~rgl_agent.training.fused.FusedGraphs`'s."""

    def __init__(self, value_net: SARLValueNetwork) -> None:
        if not can_hand_differentiate(value_net, None):
            raise ValueError(f"hand-written gradients take LM-SARL's value network with plain Linear/ReLU MLPs, "
                             f"got {type(value_net).__name__}")
        self.net = value_net
        self.mlp1, self.mlp2, self.attention, self.mlp3 = (
            _layers(s) for s in (value_net.mlp1, value_net.mlp2, value_net.attention, value_net.mlp3))

    def optimizer_params(self) -> list[nn.Parameter]:
        return list(self.net.parameters())

    def _inputs(self, robot: torch.Tensor, humans: torch.Tensor, mask: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor]:
        """Self features (B, 6) and every human's input row (B, N, 13 [+ 48 local map]), as the
        network's forward builds them."""
        b, n = mask.shape
        self_f, human_f = robot_frame_features(robot, humans, self.net.unicycle)
        parts = [self_f[:, None, :].expand(b, n, SELF_DIM), human_f]
        if self.net.with_local_map:
            parts.append(local_map(humans, mask))
        return self_f, torch.cat(parts, dim=-1)

    @torch.no_grad()
    def loss_and_grad(
        self, robot: torch.Tensor, humans: torch.Tensor, mask: torch.Tensor, target: torch.Tensor,
        next_humans: torch.Tensor | None = None, motion_weight: float = 1.0,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """robot (B, 9), humans (B, N, 5), mask (B, N) in {0, 1}, target (B,) value targets ->
        (value loss ``mean((V - target)^2)``, motion loss 0), and sets ``.grad`` of every
        parameter to the value loss's gradient. ``next_humans`` and ``motion_weight`` are unused
        (no motion network)."""
        b, n = mask.shape
        self_f, joint = self._inputs(robot, humans, mask)
        a1 = _mlp_forward(self.mlp1, joint.reshape(b * n, joint.shape[-1]))
        e1 = a1[-1]  # (B N, D1)
        d1 = e1.shape[-1]
        a2 = _mlp_forward(self.mlp2, e1)
        # every view names its sizes (no -1): a view cannot infer one from 0 elements (N = 0)
        e2 = a2[-1].view(b, n, a2[-1].shape[-1])  # (B, N, D2)
        real = mask > 0.5
        realf = real.to(e1.dtype)[..., None]  # (B, N, 1)
        count = realf.sum(dim=1, keepdim=True).clamp(min=1.0)  # (B, 1, 1)
        mean = ((e1.view(b, n, d1) * realf).sum(dim=1, keepdim=True) / count).view(b, d1)  # masked mean (B, D1)
        # the attention MLP's first layer on [e_i, mean]: the mean's share once per sample
        att0 = self.attention[0][0]
        w_e, w_m = att0.weight[:, :d1], att0.weight[:, d1:]
        per_sample = torch.addmm(att0.bias, mean, w_m.t())  # (B, H)
        h = per_sample.shape[-1]
        h0 = (e1 @ w_e.t()).view(b, n, h).add_(per_sample[:, None, :]).relu_().view(b * n, h)
        a3 = _mlp_forward(self.attention[1:], h0)
        scores = a3[-1].view(b, n)
        w = masked_softmax(scores, real)  # (B, N); 0 for padded humans
        pooled = (w[..., None] * e2).sum(dim=1)  # (B, D2)
        a4 = _mlp_forward(self.mlp3, torch.cat([self_f, pooled], dim=-1))
        err = a4[-1][:, 0] - target
        loss_v = (err * err).mean()
        # ---- backward
        g_pooled = _mlp_backward(self.mlp3, a4, (2.0 / b) * err[:, None])[:, SELF_DIM:]  # (B, D2)
        g_w = (e2 * g_pooled[:, None, :]).sum(dim=-1)  # (B, N)
        g_e2 = w[..., None] * g_pooled[:, None, :]  # (B, N, D2)
        g_scores = w * (g_w - (g_w * w).sum(dim=-1, keepdim=True))  # softmax; padded entries have w = 0
        g_h0 = _relu_grad(_mlp_backward(self.attention[1:], a3, g_scores.view(b * n, 1)), h0, 0.0)  # (B N, H)
        g_h0_sample = g_h0.view(b, n, h).sum(dim=1)  # (B, H): the per-sample term's gradient
        att0.weight.grad = torch.cat([g_h0.t() @ e1, g_h0_sample.t() @ mean], dim=1)
        att0.bias.grad = g_h0_sample.sum(0)
        g_mean = (g_h0_sample @ w_m).view(b, 1, d1)  # (B, 1, D1)
        g_e1 = (g_h0 @ w_e).view(b, n, d1).addcmul_(g_mean / count, realf).view(b * n, d1)
        g_e1 = g_e1 + _mlp_backward(self.mlp2, a2, g_e2.view(b * n, g_e2.shape[-1]))
        _mlp_backward(self.mlp1, a1, g_e1, input_grad=False)
        return loss_v, torch.zeros((), dtype=loss_v.dtype)
