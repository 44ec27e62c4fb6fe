"""A fused training forward for MP-RGL: f_V's and f_P's relational graphs in one stacked pass.

MP-RGL has two relational graph models of identical shape (not shared). Per training update
the eager path runs both graphs one after the other (~70 small ops forward, as many autograd
nodes backward); at batch 100 per-op overhead, not arithmetic, dominates. Here every weight
pair is stacked into one (2, ...) parameter and each op of the graph runs once over the stacked
dimension (batched matmuls), halving the op count of the graph part.

The policy's modules keep their own ``nn.Parameter`` objects, but their storage becomes a view
of the stacked parameter (``param.data = stacked[i]``): the optimiser steps the stacked
parameters in place and the planner, ``state_dict``, ``save`` and ``load_state_dict`` see the
same numbers with no copy per step. The function computed is the same as the eager one (the
value head reads the robot row of the last layer, which the eager ``robot_row_only`` path
computes alone); :func:`tests.test_training` checks the losses and gradients against it.
"""

from __future__ import annotations

import torch
from torch import nn

from ..nets import MotionNetwork, MPRGLValueNetwork, RelationalGraph, _node_mask, masked_softmax

__all__ = ["FusedMPRGL", "can_fuse"]


def _linears(seq: nn.Sequential) -> list[nn.Linear]:
    return [m for m in seq if isinstance(m, nn.Linear)]


def _graph_params(g: RelationalGraph) -> list[nn.Parameter]:
    out = []
    for lin in _linears(g.f_r) + _linears(g.f_h):
        out += [lin.weight, lin.bias]
    return out + [g.w_a, *g.w]


def can_fuse(value_net: nn.Module, motion_net: nn.Module | None) -> bool:
    if not isinstance(value_net, MPRGLValueNetwork) or not isinstance(motion_net, MotionNetwork):
        return False
    a, b = _graph_params(value_net.graph), _graph_params(motion_net.graph)
    ok_layers = value_net.graph.num_layers == motion_net.graph.num_layers
    return ok_layers and len(a) == len(b) and all(x.shape == y.shape for x, y in zip(a, b))


class FusedMPRGL(nn.Module):
    """Stacked view of ``value_net.graph`` (index 0) and ``motion_net.graph`` (index 1).

    ``parameters()`` yields the stacked graph parameters followed by both heads' parameters:
    give exactly these to the optimiser (the modules' own graph parameters get no gradient)."""

    def __init__(self, value_net: MPRGLValueNetwork, motion_net: MotionNetwork) -> None:
        super().__init__()
        if not can_fuse(value_net, motion_net):
            raise ValueError("the value and motion relational graphs differ in shape; cannot fuse")
        self.value_head = value_net.head
        self.motion_head = motion_net.head
        self.num_layers = value_net.graph.num_layers
        self.stacked = nn.ParameterList()
        for a, b in zip(_graph_params(value_net.graph), _graph_params(motion_net.graph)):
            s = nn.Parameter(torch.stack([a.detach(), b.detach()]).contiguous())
            a.data = s.data[0]
            b.data = s.data[1]
            self.stacked.append(s)
        # keep the heads registered as submodules so parameters() includes them
        self._n_mlp = len(_linears(value_net.graph.f_r))

    def _mlp(self, x: torch.Tensor, params: list[torch.Tensor]) -> torch.Tensor:
        """x (2, R, in) through stacked Linear+ReLU layers (ReLU after each, as f_r / f_h)."""
        for i in range(0, len(params), 2):
            w, b = params[i], params[i + 1]
            x = torch.relu(torch.baddbmm(b[:, None, :], x, w.transpose(1, 2)))
        return x

    def forward(self, robot: torch.Tensor, humans: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """robot (B, 9), humans (B, N, 5), mask (B, N) -> (V (B,), predicted next humans (B, N, 5))."""
        p = list(self.stacked)
        k = 2 * self._n_mlp
        fr, fh, w_a, ws = p[:k], p[k : 2 * k], p[2 * k], p[2 * k + 1 :]
        b, n = humans.shape[:2]
        xr = self._mlp(robot.expand(2, b, robot.shape[-1]), fr)  # (2, B, D)
        xh = self._mlp(humans.reshape(1, b * n, humans.shape[-1]).expand(2, b * n, humans.shape[-1]), fh)
        x = torch.cat([xr[:, :, None, :], xh.view(2, b, n, -1)], dim=2)  # (2, B, N+1, D)
        d = x.shape[-1]
        # products with a weight matrix fold the batch into rows: one (2, B (N+1), D) bmm each
        logits = torch.bmm(x.view(2, -1, d), w_a).view_as(x) @ x.transpose(-1, -2)
        a = masked_softmax(logits, _node_mask(mask)[:, None, :])
        h = x
        for w in ws:
            h = torch.relu(a @ torch.bmm(h.reshape(2, -1, d), w).view_as(h)) + h
        value = self.value_head(h[0, :, 0, :])[..., 0]
        pred = self.motion_head(h[1, :, 1:, :])
        return value, torch.where(mask[..., None] > 0.5, pred, humans)
