"""Lean inference kernels for the planner's hot path (no autograd, few tensor ops).

A single-observation decision of MP-RGL-Multistep evaluates 243 successor states in four network
calls. At that size the arithmetic is small and the cost is per-op overhead: each ``nn.Module``
call, ``torch.no_grad`` bookkeeping, a mask that is all ones, an ``nn.Sequential`` walk. The
functions here compute the same numbers as the modules' own ``forward`` (see
:mod:`rgl_agent.nets`) with a fraction of the ops:

- MLPs call ``F.linear`` and an in-place ReLU directly, reading each layer's current weights
  (so training updates, ``load_state_dict`` and the fused trainer's parameter views are seen);
- the relational graph of the value network runs over the full node matrix X (N + 1 rows per
  robot state) rather than the split robot/human products of
  :meth:`~rgl_agent.nets.RelationalGraph.robot_row_shared`: on CPU, fewer and larger batched
  products beat more and smaller ones for crowds of this size;
- the padding mask is applied only when there is padding (``pad`` is None otherwise): with
  every slot real, a masked softmax equals the plain one, bit for bit;
- value networks with obstacle nodes (:class:`LeanObstacleValue`) build each robot state's graph
  from its edges within the sensing range only (:func:`~rgl_agent.nets.obstacle_nodes_in_range`),
  not from every edge slot of the world, as one node matrix per state.

Every function must be called under ``torch.inference_mode()`` (they write into their own fresh
intermediates in place). They accept the planner's shapes: M nodes, K robot states per node,
N human slots, D = 32 graph features.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .nets import MotionNetwork, MPRGLValueNetwork, RelationalGraph, RGLLinearValueNetwork, obstacle_nodes_in_range

__all__ = [
    "LeanGraph",
    "LeanMLP",
    "LeanMPRGLValue",
    "LeanMotion",
    "LeanObstacleValue",
    "lean_motion",
    "lean_value",
    "mlp_layers",
    "node_padding",
]


def mlp_layers(seq: nn.Sequential) -> list[tuple[nn.Linear, bool]]:
    """The (Linear, ReLU follows) pairs of an :func:`~rgl_agent.nets.mlp` Sequential.

    Raises ValueError for any other layer type (the lean path would compute something else)."""
    layers: list[tuple[nn.Linear, bool]] = []
    for mod in seq:
        if isinstance(mod, nn.Linear):
            layers.append((mod, False))
        elif isinstance(mod, nn.ReLU) and layers and not layers[-1][1]:
            layers[-1] = (layers[-1][0], True)
        else:
            raise ValueError(f"lean MLP supports Linear layers each followed by at most one ReLU, got {mod!r}")
    return layers


class LeanMLP:
    """An :func:`~rgl_agent.nets.mlp` evaluated as ``F.linear`` + in-place ReLU per layer.

    Holds the Linear modules, not copies of their weights: every call reads the weights as they
    are now."""

    __slots__ = ("layers",)

    def __init__(self, seq: nn.Sequential) -> None:
        self.layers = mlp_layers(seq)

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        for lin, relu in self.layers:
            x = F.linear(x, lin.weight, lin.bias)
            if relu:
                x.relu_()
        return x


def node_padding(mask: torch.Tensor) -> torch.Tensor | None:
    """Padding of the graph nodes: (M, N) human mask -> (M, 1, N + 1) bool, True for a padded
    slot (the robot node, index 0, is never padded); None when every slot is real."""
    real = mask > 0.5
    if bool(real.all()):
        return None
    return torch.cat([torch.zeros_like(real[:, :1]), ~real], dim=1)[:, None, :]


def _softmax_rows_(logits: torch.Tensor, pad: torch.Tensor | None) -> torch.Tensor:
    """Row softmax over real nodes, in place on ``logits`` (a fresh tensor).

    Padded columns get exactly 0: their logit is set to the dtype's lowest value for the row max,
    then to 0 for the exp, whose result is set to 0 (torch's CPU exp of an argument below about -87,
    where float32 underflows, takes a slow path: measured 20x to 40x the time of the whole exp on
    (2025, 22, 22) logits with half the columns padded). Every row has the robot column, so the
    denominator is >= 1 and needs no guard. Written out because ``torch.softmax`` on CPU is slower
    for rows this short."""
    if pad is None:
        logits.sub_(logits.amax(dim=-1, keepdim=True)).exp_()
    else:
        logits.masked_fill_(pad, torch.finfo(logits.dtype).min)
        logits.sub_(logits.amax(dim=-1, keepdim=True)).masked_fill_(pad, 0.0).exp_().masked_fill_(pad, 0.0)
    return logits.div_(logits.sum(dim=-1, keepdim=True))


class LeanGraph:
    """A :class:`~rgl_agent.nets.RelationalGraph` with two layers, evaluated leanly."""

    __slots__ = ("f_h", "f_r", "graph")

    def __init__(self, graph: RelationalGraph) -> None:
        if graph.num_layers != 2:
            raise ValueError(f"the lean relational graph has 2 layers, got {graph.num_layers}")
        self.graph = graph
        self.f_r, self.f_h = LeanMLP(graph.f_r), LeanMLP(graph.f_h)

    def relation(self, x: torch.Tensor, pad: torch.Tensor | None) -> torch.Tensor:
        """A = row-softmax(X W_a X^T) for X (G, N + 1, D) -> (G, N + 1, N + 1)."""
        return _softmax_rows_(torch.matmul(x, self.graph.w_a) @ x.transpose(1, 2), pad)

    def layer1(self, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        """H1 = relu(A X W(0)) + X, all rows, (G, N + 1, D)."""
        return (a @ torch.matmul(x, self.graph.w[0])).relu_().add_(x)


class LeanMPRGLValue:
    """MP-RGL's f_V (:class:`~rgl_agent.nets.MPRGLValueNetwork`) on K robot states per node."""

    __slots__ = ("graph", "head", "net")
    #: it takes the node padding of :func:`node_padding`, no edges
    obstacle_nodes = False

    def __init__(self, net: MPRGLValueNetwork) -> None:
        self.net = net
        self.graph = LeanGraph(net.graph)
        self.head = LeanMLP(net.head)

    def __call__(self, robot: torch.Tensor, humans: torch.Tensor, pad: torch.Tensor | None) -> torch.Tensor:
        """robot (M, K, 9), humans (M, N, 5), pad from :func:`node_padding` -> values (M, K).

        The K robot states of a node share its humans, so every product that involves only
        humans is computed once per node and every product with a robot state is one large
        matrix product over the node's K states (no per-state batched products, which are
        slow for (N + 1) x D matrices)."""
        m, k, _ = robot.shape
        n = humans.shape[1]
        g = self.graph.graph
        wa, w0, w1 = g.w_a, g.w[0], g.w[1]
        xr = self.graph.f_r(robot)  # (M, K, D)
        xh = self.graph.f_h(humans)  # (M, N, D)
        xht = xh.transpose(1, 2)  # (M, D, N)
        ph = torch.matmul(xh, wa)  # (M, N, D): x_h W_a
        xra = torch.matmul(xr, wa)  # (M, K, D): x_r W_a
        logits = torch.empty((m, k, n + 1, n + 1), dtype=xr.dtype, device=xr.device)
        torch.sum(xra * xr, dim=-1, keepdim=True, out=logits[:, :, 0, :1])  # x_r W_a x_r
        torch.matmul(xra, xht, out=logits[:, :, 0, 1:])  # x_r W_a x_h
        logits[:, :, 1:, 0] = xr @ ph.transpose(1, 2)  # x_h W_a x_r
        logits[:, :, 1:, 1:] = (ph @ xht)[:, None]  # x_h W_a x_h, the same for the K states
        a = _softmax_rows_(logits, None if pad is None else pad[:, None])  # (M, K, N + 1, N + 1)
        # layer 1, all rows: relu(A X W(0)) = relu(A[:, 0] (x_r W(0)) + A[:, 1:] (X_h W(0)))
        t = (a[..., 1:].reshape(m, k * (n + 1), n) @ torch.matmul(xh, w0)).view(m, k, n + 1, -1)
        t = t.addcmul_(a[..., :1], torch.matmul(xr, w0)[:, :, None, :]).relu_()  # (M, K, N + 1, D)
        # layer 2, robot row only: relu(A[0] H1 W(1)) + H1[0], H1 = t + X
        a0 = a[:, :, 0, :]  # (M, K, N + 1)
        agg = (a0[..., None] * t).sum(dim=2).addcmul_(a0[..., :1], xr).add_(a0[..., 1:] @ xh)
        r = torch.matmul(agg, w1).relu_().add_(t[:, :, 0, :]).add_(xr)
        return self.head(r)[..., 0]


class LeanMotion:
    """MP-RGL's f_P (:class:`~rgl_agent.nets.MotionNetwork`): the humans' next states."""

    __slots__ = ("graph", "head", "net")

    def __init__(self, net: MotionNetwork) -> None:
        self.net = net
        self.graph = LeanGraph(net.graph)
        self.head = LeanMLP(net.head)

    def __call__(self, robot: torch.Tensor, humans: torch.Tensor, mask: torch.Tensor,
                 pad: torch.Tensor | None) -> torch.Tensor:
        """robot (M, 9), humans (M, N, 5), mask (M, N), pad -> next humans (M, N, 5); padded
        slots keep their input rows, as the module does."""
        g = self.graph
        x = torch.cat([g.f_r(robot)[:, None, :], g.f_h(humans)], dim=1)  # (M, N + 1, D)
        a = g.relation(x, pad)
        h1 = g.layer1(x, a)
        # last layer, human rows only (the motion head reads nothing else)
        h2 = (a[:, 1:, :] @ torch.matmul(h1, g.graph.w[1])).relu_().add_(h1[:, 1:, :])
        pred = self.head(h2)
        return pred if pad is None else torch.where(mask[..., None] > 0.5, pred, humans)


class LeanObstacleValue:
    """A value network with obstacle nodes (:class:`~rgl_agent.nets.MPRGLValueNetwork` or
    :class:`~rgl_agent.nets.RGLLinearValueNetwork`, ``obstacle_nodes``, two graph layers) on the
    planner's batches: M nodes, K robot states per node, N human slots, O edge slots per node.

    What it saves over the module's forward:

    - the module embeds every edge slot of the observations for every robot state (f_o on M K O
      rows, O = 36 in CrowdObstacles-v0) and masks the far ones; here each state's graph gets its
      edges within the sensing range only (:func:`~rgl_agent.nets.obstacle_nodes_in_range`, O' the
      most any state has), and f_o runs on the real (state, edge) pairs only (a masked node's row
      feeds no real node: its column weight is exactly 0);
    - the module's block form (people and obstacle blocks of A as separate products, and the full
      A it returns for explanations) becomes one node matrix X = [x_r; X_h; X_o] per state and one
      product per step, the robot row only in the last layer.

    Values equal the module's to float32 rounding. Where no state of the call has an edge within
    range (O' = 0), the result is bit for bit this evaluator's values without edges; a state without
    an edge in range in a call where other states have some gets its no-edge values to rounding only
    (its masked columns add exact zeros, but to sums of another length)."""

    __slots__ = ("f_h", "f_o", "f_r", "graph", "head", "net")
    #: the planner passes the nodes' mask and obstacles to it, as to a module with obstacle nodes
    obstacle_nodes = True

    def __init__(self, net: MPRGLValueNetwork | RGLLinearValueNetwork) -> None:
        if net.graph.num_layers != 2:
            raise ValueError(f"the lean relational graph has 2 layers, got {net.graph.num_layers}")
        self.net, self.graph = net, net.graph
        self.f_r, self.f_h, self.f_o = LeanMLP(net.graph.f_r), LeanMLP(net.graph.f_h), LeanMLP(net.graph.f_o)
        self.head = LeanMLP(net.head)

    def _people(self, robot: torch.Tensor, humans: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Embedded robot (M, K, D) and human nodes (M, K, N, D) of each robot state."""
        if type(self.net) is RGLLinearValueNetwork:  # robot-centric: per state
            self_f, human_f = self.net.node_features(robot, humans)
            return self.f_r(self_f), self.f_h(human_f)
        m, k, _ = robot.shape
        xh = self.f_h(humans)  # world frame: once per node, shared by its K states
        return self.f_r(robot), xh[:, None].expand(m, k, *xh.shape[1:])

    def __call__(self, robot: torch.Tensor, humans: torch.Tensor, mask: torch.Tensor,
                 obstacles: torch.Tensor | None = None, obstacle_mask: torch.Tensor | None = None) -> torch.Tensor:
        """robot (M, K, 9), humans (M, N, 5), mask (M, N), obstacles (M, O, 4) and obstacle_mask (M, O)
        (or neither) -> values (M, K)."""
        feats, real = obstacle_nodes_in_range(robot, obstacles, obstacle_mask, self.net.obstacle_range)
        m, k, o = real.shape
        g = self.graph
        d = g.w_a.shape[0]
        xr, xh = self._people(robot, humans)
        xo = xr.new_zeros((m, k, o, d))
        if o:
            xo[real] = self.f_o(feats[real])
        x = torch.cat([xr[:, :, None, :], xh, xo], dim=2)  # (M, K, T, D), T = N + 1 + O'
        u = torch.matmul(x, torch.cat([g.w_a, g.w[0]], dim=1))  # X [W_a | W(0)]
        logits = u[..., :d] @ x.transpose(-1, -2)  # (M, K, T, T)
        robot_col = torch.ones((m, k, 1), dtype=torch.bool, device=real.device)
        columns = torch.cat([robot_col, (mask > 0.5)[:, None].expand(m, k, mask.shape[1]), real], dim=2)
        a = _softmax_rows_(logits, ~columns[:, :, None, :])  # masked columns (padding, far edges): exactly 0
        h1 = (a @ u[..., d:]).relu_().add_(x)  # H1 = relu(A X W(0)) + X
        r = torch.matmul((a[..., :1, :] @ h1)[..., 0, :], g.w[1]).relu_().add_(h1[..., 0, :])
        return self.head(r)[..., 0]


def lean_value(net: nn.Module) -> LeanMPRGLValue | LeanObstacleValue | None:
    """The lean evaluator of a value network, or None when there is none for its type (the planner
    then calls the module itself)."""
    if type(net) in (MPRGLValueNetwork, RGLLinearValueNetwork) and net.obstacle_nodes:
        return LeanObstacleValue(net) if net.graph.num_layers == 2 else None
    if type(net) is MPRGLValueNetwork and net.graph.num_layers == 2:
        return LeanMPRGLValue(net)
    return None


def lean_motion(net: nn.Module | None) -> LeanMotion | None:
    """The lean evaluator of a motion network, or None (see :func:`lean_value`)."""
    if type(net) is MotionNetwork and net.graph.num_layers == 2:
        return LeanMotion(net)
    return None
