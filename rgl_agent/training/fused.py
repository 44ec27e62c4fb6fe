"""Fused training updates for the relational graph methods: MP-RGL's f_V and f_P graphs in one
stacked pass, RGL-Linear's value graph alone, both with hand-written gradients.

MP-RGL has two relational graph models of identical shape (not shared). Per training update
the eager path runs both graphs one after the other (~70 small ops forward, as many autograd
nodes backward); at batch 100 per-op overhead, not arithmetic, dominates. Here every weight
pair is stacked into one (2, ...) parameter and each op of the graph runs once over the stacked
dimension (batched matmuls), halving the op count of the graph part. RGL-Linear's single value
graph runs the same code with a stack of one (its robot-centric features, which have no
parameters, computed first). MP-RGL with the robot-centric f_V (``value_frame="robot-centric"``,
an ablation: RGL-Linear's value network beside f_P) stacks the two graphs too; only the first
layers of f_r and f_h differ in shape there (f_V reads 6 + 7 robot-centric features, f_P the raw
9 + 5 state values), so those two layers run once per graph and everything after them stacked. The robot-centric f_P
(``motion_frame="robot-centric"``, :class:`~rgl_agent.nets.RobotCentricMotionNetwork`) reads the
same robot-centric features as RGL-Linear's value network and predicts in the robot-centric
frame: its motion loss compares with the true next human states expressed in that frame (as the
eager step does), so no gradient flows through the map back to the world frame.

A value network with obstacle nodes (``obstacle_nodes``) adds the states' obstacle edges to its graph
as more nodes, after the humans, embedded by its f_o (:meth:`FusedGraphs.obstacle_nodes` gathers a
minibatch's edges within range); f_P's graph has none, so with obstacle nodes the two graphs' relation
matrices and GCN layers (of different node counts) run one after the other, f_r and f_h still stacked.
Masked nodes get weight exactly 0 in the relation matrix and exactly 0 gradient. The value graph with
obstacle nodes computes its last GCN layer for the robot row only (the value head reads nothing else),
forward and backward; without obstacle nodes every row is computed, as before (the trainer's golden
files are bit for bit that path).

The policy's modules keep their own ``nn.Parameter`` objects. For two graphs their storage
becomes a view of the stacked parameter (``param.data = stacked[i]``): the optimiser steps the
stacked parameters in place and the planner, ``state_dict``, ``save`` and ``load_state_dict``
see the same numbers with no copy per step. First-layer weights of different shapes are not
stacked: the optimiser steps the modules' own parameters. For one graph the module's own
parameters are used as they are (viewed with a leading dim of 1), so the optimiser sees exactly
the eager path's parameter list. The function computed is the same as the eager one (the value head reads the
robot row of the last layer, which the eager ``robot_row_only`` path computes alone).

:meth:`FusedGraphs.loss_and_grad` is the training step's path: the same forward without an
autograd graph, then the gradients of the losses written out by hand (about 40 tensor ops for
MP-RGL, against about 100 autograd nodes). At batch 100 it is about 1.5x faster than
``forward`` + ``backward`` for MP-RGL; :mod:`tests.test_training` checks that the losses and
every gradient equal autograd's.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from ..features import humans_from_robot_frame, humans_to_robot_frame, robot_frame_features
from ..nets import (
    MotionNetwork,
    MPRGLValueNetwork,
    RelationalGraph,
    RGLLinearValueNetwork,
    RobotCentricMotionNetwork,
    _node_mask,
    masked_softmax,
    obstacle_nodes_in_range,
)

__all__ = ["OBSTACLE_SLOT_STEP", "FusedGraphs", "can_fuse"]

#: The value graph's obstacle nodes of a minibatch fill a multiple of this many slots
#: (:meth:`FusedGraphs.obstacle_nodes`): few distinct shapes, so a compiled update compiles a few times only.
OBSTACLE_SLOT_STEP = 8


def _cat_graphs(parts: list[torch.Tensor]) -> torch.Tensor:
    """The groups' per-graph tensors joined along the graph dim (one group: itself, no copy)."""
    return parts[0] if len(parts) == 1 else torch.cat(parts)


_relu_grad = torch.ops.aten.threshold_backward.default  # grad * (out > 0): one kernel, no bool temporaries


def _linears(seq: nn.Sequential) -> list[nn.Linear]:
    return [m for m in seq if isinstance(m, nn.Linear)]


def _graph_params(g: RelationalGraph) -> list[nn.Parameter]:
    out = []
    for lin in _linears(g.f_r) + _linears(g.f_h):
        out += [lin.weight, lin.bias]
    return out + [g.w_a, *g.w]


def _is_plain_mlp(seq: nn.Sequential, last_relu: bool) -> bool:
    """Linear (ReLU Linear)* [ReLU]: the only layer pattern the hand-written backward knows."""
    kinds = [type(m) for m in seq]
    want = []
    for i in range(len(_linears(seq))):
        want += [nn.Linear, nn.ReLU]
    if not last_relu:
        want = want[:-1]
    return kinds == want


def _graphs(value_net: nn.Module, motion_net: nn.Module | None) -> list[RelationalGraph] | None:
    """The relational graphs one update trains, or None if the pair is not one :class:`FusedGraphs` knows."""
    if not isinstance(value_net, (MPRGLValueNetwork, RGLLinearValueNetwork)):
        return None
    if motion_net is None:
        return [value_net.graph]
    ok = isinstance(motion_net, (MotionNetwork, RobotCentricMotionNetwork))
    return [value_net.graph, motion_net.graph] if ok else None


def _feature_key(net: nn.Module | None) -> tuple[str, bool] | None:
    """What a network's graph reads: None (the raw states) or ("robot-centric", unicycle)."""
    if isinstance(net, (RGLLinearValueNetwork, RobotCentricMotionNetwork)):
        return ("robot-centric", bool(net.unicycle))
    return None


def _first_layer_positions(g: RelationalGraph) -> tuple[int, int]:
    """Positions in :func:`_graph_params` of f_r's and f_h's first-layer weights: the only
    parameters whose shape depends on the graph's input features."""
    return 0, 2 * len(_linears(g.f_r))


def can_fuse(value_net: nn.Module, motion_net: nn.Module | None) -> bool:
    """True for MP-RGL (f_V and f_P graphs of one shape, or RGL-Linear's value network as f_V:
    graphs that differ only in their input features) and for RGL-Linear's value network alone
    (no motion network), with plain Linear/ReLU MLPs everywhere; the value network may have obstacle
    nodes (its graph's f_o a plain MLP too)."""
    graphs = _graphs(value_net, motion_net)
    if graphs is None:
        return False
    if getattr(value_net, "obstacle_nodes", False) and not _is_plain_mlp(value_net.graph.f_o, True):
        return False
    heads = [value_net.head] + ([motion_net.head] if motion_net is not None else [])
    if not (all(g.num_layers == graphs[0].num_layers for g in graphs)
            and all(_is_plain_mlp(g.f_r, True) and _is_plain_mlp(g.f_h, True) for g in graphs)
            and all(_is_plain_mlp(h, False) for h in heads)):
        return False
    shapes = [[p.shape for p in _graph_params(g)] for g in graphs]
    if any(len(s) != len(shapes[0]) for s in shapes):
        return False
    firsts = _first_layer_positions(graphs[0])
    if not all(s[i] == shapes[0][i] if i not in firsts else s[i][0] == shapes[0][i][0]  # inputs may differ
               for s in shapes for i in range(len(s))):
        return False
    # graphs whose first layers have one shape are fed one input (FusedGraphs._forward_parts): it
    # must be the same features for all of them
    same_inputs = all(s[i] == shapes[0][i] for s in shapes for i in firsts)
    keys = {_feature_key(value_net)} | ({_feature_key(motion_net)} if motion_net is not None else set())
    return not same_inputs or len(keys) == 1


class FusedGraphs(nn.Module):
    """The relational graph(s) of one training update, stacked: graph 0 is the value network's,
    graph 1 (MP-RGL only) the motion network's.

    Give :meth:`optimizer_params` to the optimiser: for MP-RGL the stacked graph parameters and
    both heads' parameters (the modules' own graph parameters then get no gradient); for one
    graph the value network's own ``parameters()``, unchanged."""

    def __init__(self, value_net: nn.Module, motion_net: nn.Module | None = None) -> None:
        super().__init__()
        if not can_fuse(value_net, motion_net):
            raise ValueError(
                f"cannot fuse {type(value_net).__name__} with {type(motion_net).__name__}: "
                "MP-RGL's value and motion networks (graphs of one shape) or RGL-Linear's value network alone"
            )
        graphs = _graphs(value_net, motion_net)
        self.value_head = value_net.head  # registered as submodules: parameters() includes the heads
        self.motion_head = motion_net.head if motion_net is not None else None
        self.num_graphs = len(graphs)
        self.num_layers = graphs[0].num_layers
        # per graph: None (it reads the raw states) or RGL-Linear's robot-centric feature transform
        self._features = [_feature_key(value_net)] + ([_feature_key(motion_net)] if motion_net is not None else [])
        #: the motion network predicts in the robot-centric frame (its loss target is mapped there)
        self._motion_robot_centric = isinstance(motion_net, RobotCentricMotionNetwork)
        #: the value graph's obstacle-edge embedding f_o (None without obstacle nodes): its nodes join
        #: the value graph only, after the humans; f_P's graph has none
        self.f_o = value_net.graph.f_o if getattr(value_net, "obstacle_nodes", False) else None
        self.obstacle_range = getattr(value_net, "obstacle_range", None)
        self.stacked = nn.ParameterList()
        #: first-layer weights of different shapes, one per graph, kept apart (the modules' own)
        self.per_graph = nn.ParameterList()
        #: for each position of :func:`_graph_params`: ("stacked", i) or ("per_graph", [i per graph])
        self._layout: list[tuple[str, Any]] = []
        if self.num_graphs == 1:
            self.stacked.extend(_graph_params(graphs[0]))
            self._layout = [("stacked", i) for i in range(len(self.stacked))]
            self._optimizer_params = list(value_net.parameters())
        else:
            for ps in zip(*(_graph_params(g) for g in graphs)):
                if any(q.shape != ps[0].shape for q in ps):
                    self._layout.append(("per_graph", list(range(len(self.per_graph), len(self.per_graph) + len(ps)))))
                    self.per_graph.extend(ps)
                    continue
                st = nn.Parameter(torch.stack([q.detach() for q in ps]).contiguous())
                for i, q in enumerate(ps):
                    q.data = st.data[i]
                self._layout.append(("stacked", len(self.stacked)))
                self.stacked.append(st)
            self._optimizer_params = list(self.parameters())
        self._n_mlp = len(_linears(graphs[0].f_r))

    def optimizer_params(self) -> list[nn.Parameter]:
        """The parameters whose ``.grad`` :meth:`loss_and_grad` sets, in the optimiser's order."""
        return list(self._optimizer_params)

    def _inputs(self, robot: torch.Tensor, humans: torch.Tensor) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        """Each graph's node inputs: the raw states robot (B, 9), humans (B, N, 5) (MP-RGL) or
        RGL-Linear's robot-centric features, robot (B, 6) and humans (B, N, 7)."""
        inputs: dict[Any, tuple[torch.Tensor, torch.Tensor]] = {None: (robot, humans)}
        for key in self._features:  # each distinct transform once
            if key not in inputs:
                inputs[key] = robot_frame_features(robot, humans, unicycle=key[1])
        return [inputs[k][0] for k in self._features], [inputs[k][1] for k in self._features]

    def _split(self) -> tuple[list[Any], list[Any], torch.Tensor, list[torch.Tensor]]:
        """The parameters by role: (f_r's [w1, b1, ...], f_h's [w1, b1, ...], W_a, [W(0), W(1), ...]),
        each stacked (G, ...); a first-layer weight of per-graph shapes is a list of G tensors."""
        if self.num_graphs == 1:
            p: list[Any] = [q[None] for q in self.stacked]
        else:
            p = [self.stacked[i] if kind == "stacked" else [self.per_graph[j] for j in i] for kind, i in self._layout]
        k = 2 * self._n_mlp
        return p[:k], p[k : 2 * k], p[2 * k], p[2 * k + 1 :]

    def _graph_grads(self, grads: list[torch.Tensor | list[torch.Tensor]]) -> None:
        """Set ``.grad`` of the graph parameters from per-position gradients (as :meth:`_split`;
        one graph's are (1, ...) and are viewed as its modules' own shapes)."""
        for (kind, i), grad in zip(self._layout, grads):
            if kind == "stacked":
                self.stacked[i].grad = grad.view(self.stacked[i].shape)
            else:
                for j, gj in zip(i, grad):
                    self.per_graph[j].grad = gj

    def _forward_parts(
        self, robots: list[torch.Tensor], humans: list[torch.Tensor], mask: torch.Tensor,
        obstacle_nodes: tuple[torch.Tensor, torch.Tensor] | None = None,
    ) -> dict[str, Any]:
        """The stacked forward, keeping every intermediate the hand-written backward needs.

        robots [(B, R_g)], humans [(B, N, F_g)]: each graph's node inputs (:meth:`_inputs`);
        obstacle_nodes: the value graph's obstacle nodes, edge features (B, O, 8) and which are real
        (B, O) bool (:meth:`obstacle_nodes`), or None without obstacle nodes.
        Shapes: G graphs (graph index 0 is f_V's, 1 f_P's), B samples, N humans, D = x_dim.
        r_acts / h_acts: [input, output of each stacked Linear+ReLU] of f_r (G, B, .) / f_h
        (G, B N, .), the input a list of G tensors where the graphs' inputs differ in shape; o_acts
        the same of f_o (1, B O, .) (None without obstacle nodes). ``relations``: one entry per
        group of graphs with one node count M (:meth:`_relation_forward`): all graphs in one group
        (M = N + 1) without obstacle nodes; with them the value graph alone (M = N + 1 + O, the
        obstacle nodes after the humans), then f_P's graph (M = N + 1). v_acts / m_acts: [input,
        output of each Linear] of the value head on f_V's robot row (B, D) and of the motion head
        on f_P's human rows (B N, D) (None without a motion network). Differentiable (autograd sees
        it when :meth:`forward` runs with grad on)."""
        fr, fh, w_a, ws = self._split()
        g = self.num_graphs
        b, n = mask.shape
        if isinstance(fr[0], list):  # inputs of per-graph shapes: the first layers run once per graph
            r_acts: list[Any] = [robots]
            h_acts: list[Any] = [[h.reshape(b * n, h.shape[-1]) for h in humans]]
        else:  # graphs of one shape read the same inputs (MP-RGL's f_V and f_P, or a single graph): no copy
            r_acts = [robots[0].expand(g, b, robots[0].shape[-1])]
            h_acts = [humans[0].reshape(1, b * n, humans[0].shape[-1]).expand(g, b * n, humans[0].shape[-1])]
        stacks = [(r_acts, fr), (h_acts, fh)]
        o_acts: list[Any] | None = None
        if obstacle_nodes is not None:
            feats = obstacle_nodes[0]
            o_acts = [feats.reshape(1, b * feats.shape[1], feats.shape[-1])]
            stacks.append((o_acts, self._f_o_params()))
        for acts, params in stacks:
            for i in range(0, len(params), 2):
                if isinstance(params[i], list):
                    y = torch.stack([torch.addmm(params[i + 1][k], acts[-1][k], params[i][k].t()) for k in range(g)])
                else:
                    y = torch.baddbmm(params[i + 1][:, None, :], acts[-1], params[i].transpose(1, 2))
                acts.append(y.relu_())
        xr, xh = r_acts[-1], h_acts[-1]
        d = xr.shape[-1]
        x = torch.cat([xr[:, :, None, :], xh.view(g, b, n, d)], dim=2)  # (G, B, N+1, D)
        real = _node_mask(mask)[:, None, :]  # (B, 1, N+1)
        if o_acts is None:
            relations = [self._relation_forward(x, real, w_a, ws)]
        else:
            xo = o_acts[-1].view(1, b, -1, d)
            relations = [self._relation_forward(torch.cat([x[:1], xo], dim=2),
                                                torch.cat([real, obstacle_nodes[1][:, None, :]], dim=-1),
                                                w_a[:1], [w[:1] for w in ws], robot_row_only=True)]
            if g > 1:
                relations.append(self._relation_forward(x[1:], real, w_a[1:], [w[1:] for w in ws]))
        # per graph (B, M_g, D), or (B, 1, D) where only the robot row of the last layer was computed
        tops = [t for r in relations for t in r["hs"][-1].view(-1, b, r["hs"][-1].shape[1], d)]
        motion = None if self.motion_head is None else self._head_forward(
            self.motion_head, tops[1][:, 1 : n + 1, :].reshape(b * n, d))
        return {"r_acts": r_acts, "h_acts": h_acts, "o_acts": o_acts, "relations": relations,
                "v_acts": self._head_forward(self.value_head, tops[0][:, 0, :]), "m_acts": motion}

    @staticmethod
    def _relation_forward(
        x: torch.Tensor, real: torch.Tensor, w_a: torch.Tensor, ws: list[torch.Tensor], robot_row_only: bool = False
    ) -> dict:
        """Relation matrix and GCN layers of G' graphs of M nodes: x (G', B, M, D) node embeddings,
        real (B, 1, M) bool which nodes are real, w_a (G', D, D), ws [W(l) (G', D, D)].
        Returns {"x": X (G' B, M, D), "xw": X W_a, "a": A (G' B, M, M), "hs": [H(0), ..., H(L)],
        "zs" / "ss": per layer H(l) W(l) and A H(l) W(l)}. With ``robot_row_only`` the last layer's
        A H W and H(L) are the robot row's alone, (G' B, 1, D): for a graph whose other rows of H(L)
        feed nothing (the value head reads the robot row only; f_P's graph needs every human row)."""
        g, b, m, d = x.shape
        x = x.reshape(g * b, m, d)
        # products with a weight matrix fold the batch into rows: one (G, B M, D) bmm each
        xw = torch.bmm(x.view(g, b * m, d), w_a).view(g * b, m, d)
        logits = torch.bmm(xw, x.transpose(1, 2))
        a = masked_softmax(logits.view(g, b, m, m), real).view(g * b, m, m)
        hs, zs, ss = [x], [], []
        for layer, w in enumerate(ws):  # H(l+1) = relu(A (H(l) W(l))) + H(l)
            z = torch.bmm(hs[-1].view(g, b * m, d), w).view(g * b, m, d)
            rows = 1 if robot_row_only and layer == len(ws) - 1 else m  # the robot row is row 0
            s_ = torch.bmm(a[:, :rows], z)
            zs.append(z)
            ss.append(s_)
            hs.append(torch.relu(s_) + hs[-1][:, :rows])
        return {"x": x, "xw": xw, "a": a, "hs": hs, "zs": zs, "ss": ss}

    @staticmethod
    def _relation_backward(
        r: dict, g_h: torch.Tensor, w_a: torch.Tensor, ws: list[torch.Tensor]
    ) -> tuple[torch.Tensor, torch.Tensor, list[torch.Tensor]]:
        """The backward of :meth:`_relation_forward` ``r`` from g_h = dLoss/dH(L) (G' B, M, D), or
        (G' B, 1, D) where the last layer is the robot row's alone: returns (dLoss/dX (G' B, M, D),
        dLoss/dW_a (G', D, D), [dLoss/dW(l) (G', D, D)]). Padded nodes (a = 0 in their columns) get
        exactly 0."""
        x, xw, a, hs, zs, ss = r["x"], r["xw"], r["a"], r["hs"], r["zs"], r["ss"]
        gb, m, d = x.shape
        g = w_a.shape[0]
        b = gb // g
        g_a = torch.zeros_like(a)
        g_ws = []
        for layer in range(len(ws) - 1, -1, -1):
            g_s = _relu_grad(g_h, ss[layer], 0.0)
            rows = g_s.shape[1]  # m, or 1: the robot row's last layer (its other rows of A get no gradient)
            g_a[:, :rows].baddbmm_(g_s, zs[layer].transpose(1, 2))
            g_z = torch.bmm(a[:, :rows].transpose(1, 2), g_s).view(g, b * m, d)
            g_ws.append(torch.bmm(hs[layer].view(g, b * m, d).transpose(1, 2), g_z))
            g_through = torch.bmm(g_z, ws[layer].transpose(1, 2)).view(g * b, m, d)
            if rows == m:
                g_h = g_h + g_through  # residual + through W
            else:  # the residual reaches the robot row only
                g_through[:, :rows] += g_h
                g_h = g_through
        g_ws.reverse()
        g_logits = a * (g_a - (g_a * a).sum(dim=-1, keepdim=True))  # softmax; padded columns have a = 0
        g_xw = torch.bmm(g_logits, x)
        g_wa = torch.bmm(x.view(g, b * m, d).transpose(1, 2), g_xw.view(g, b * m, d))
        g_x = (
            g_h
            + torch.bmm(g_logits.transpose(1, 2), xw)
            + torch.bmm(g_xw.view(g, b * m, d), w_a.transpose(1, 2)).view(g * b, m, d)
        )
        return g_x, g_wa, g_ws

    def _f_o_own_params(self) -> list[nn.Parameter]:
        """f_o's own parameters [w1, b1, w2, b2]."""
        return [q for lin in _linears(self.f_o) for q in (lin.weight, lin.bias)]

    def _f_o_params(self) -> list[torch.Tensor]:
        """f_o's [w1, b1, w2, b2] viewed with a leading graph dim of 1 (the value graph's alone)."""
        return [q[None] for q in self._f_o_own_params()]

    def obstacle_nodes(
        self, robot: torch.Tensor, obstacles: torch.Tensor | None, obstacle_mask: torch.Tensor | None
    ) -> tuple[torch.Tensor, torch.Tensor] | None:
        """The value graph's obstacle nodes of states robot (B, 9) with edges obstacles (B, O, 4) and
        obstacle_mask (B, O) (both None: a world without obstacles): features (B, O', 8) and real
        (B, O') bool; None for a value network without obstacle nodes.

        Each state's real edges within the sensing range come first
        (:func:`~rgl_agent.nets.obstacle_nodes_in_range`), masked slots after them up to O' = the most
        any state of the minibatch has, rounded up to a multiple of :data:`OBSTACLE_SLOT_STEP` (at
        most O). Masked nodes get weight exactly 0, so this is the network's function to float
        rounding (the order of the sums differs) at a fraction of the cost: in a world mix padded to
        36 edge slots a minibatch's states have 5 edges in range on average and at most about 20."""
        if self.f_o is None:
            return None
        feats, real = obstacle_nodes_in_range(robot[:, None], obstacles, obstacle_mask, self.obstacle_range)
        feats, real = feats[:, 0], real[:, 0]
        count = feats.shape[1]
        size = -(-count // OBSTACLE_SLOT_STEP) * OBSTACLE_SLOT_STEP
        pad = min(size, count if obstacles is None else obstacles.shape[1]) - count
        if pad > 0:  # masked slots: zero features, never real
            feats = torch.cat([feats, feats.new_zeros(feats.shape[0], pad, feats.shape[-1])], dim=1)
            real = torch.cat([real, real.new_zeros(real.shape[0], pad)], dim=1)
        return feats, real

    def forward(
        self, robot: torch.Tensor, humans: torch.Tensor, mask: torch.Tensor,
        obstacles: torch.Tensor | None = None, obstacle_mask: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """robot (B, 9), humans (B, N, 5), mask (B, N) -> (V (B,), predicted next humans (B, N, 5),
        or None without a motion network); obstacles (B, O, 4), obstacle_mask (B, O) are read by a
        value graph with obstacle nodes only."""
        f = self._forward_parts(*self._inputs(robot, humans), mask,
                                self.obstacle_nodes(robot, obstacles, obstacle_mask))
        if f["m_acts"] is None:
            return f["v_acts"][-1][:, 0], None
        pred = f["m_acts"][-1].view(humans.shape)
        if self._motion_robot_centric:
            pred = humans_from_robot_frame(robot, pred)
        return f["v_acts"][-1][:, 0], torch.where(mask[..., None] > 0.5, pred, humans)

    @torch.no_grad()
    def loss_and_grad(
        self, robot: torch.Tensor, humans: torch.Tensor, mask: torch.Tensor, target: torch.Tensor,
        next_humans: torch.Tensor | None = None, motion_weight: float = 1.0,
        obstacle_nodes: tuple[torch.Tensor, torch.Tensor] | None = None,
        value_norm: torch.Tensor | None = None, motion_norm: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The training losses and their gradients, without autograd.

        robot (B, 9), humans (B, N, 5), mask (B, N) in {0, 1}, target (B,) value targets,
        next_humans (B, N, 5) the true next world-frame human states (MP-RGL; expressed in the
        robot-centric frame of ``robot`` here for the robot-centric f_P, whose prediction is in that
        frame); obstacle_nodes: the value graph's obstacle nodes of the states (:meth:`obstacle_nodes`),
        None without obstacle nodes. Returns (value loss, motion
        loss): ``mean((V - target)^2)`` and ``sum(w (pred - next)^2) / max(1, 5 sum(w))`` with w
        the mask (0 without a motion network), the same as the eager training step, and sets
        ``.grad`` of every parameter in :meth:`optimizer_params` to the gradient of
        ``value loss + motion_weight * motion loss``.

        value_norm / motion_norm (0-d tensors): the denominators of the two losses in place of B and
        ``max(1, 5 sum(w))``: a part of a minibatch (:mod:`.buckets`) given the whole minibatch's returns
        its share of the whole minibatch's losses and gradients (the shares sum to them). Tensors, not
        numbers, so that a compiled update does not specialise on them.
        """
        fr, fh, w_a, ws = self._split()
        g = self.num_graphs
        b, n = mask.shape
        f = self._forward_parts(*self._inputs(robot, humans), mask, obstacle_nodes)
        relations, v_acts, m_acts = f["relations"], f["v_acts"], f["m_acts"]
        d = relations[0]["x"].shape[-1]
        err_v = v_acts[-1][:, 0] - target
        if value_norm is None:
            loss_v, g_v = (err_v * err_v).mean(), (2.0 / b) * err_v[:, None]
        else:
            loss_v, g_v = (err_v * err_v).sum() / value_norm, (2.0 / value_norm) * err_v[:, None]
        # ---- backward: dLoss/dH(L) of every group of graphs, (G', B, M, D)
        g_tops = [torch.zeros(r["x"].shape[0] // b, b, r["hs"][-1].shape[1], d, dtype=v_acts[-1].dtype)
                  for r in relations]
        g_tops[0][0, :, 0] = self._head_backward(self.value_head, v_acts, g_v)
        if m_acts is None:
            loss_m = torch.zeros((), dtype=loss_v.dtype)
        else:
            hd = humans.shape[-1]
            pred = m_acts[-1].view(b, n, hd)
            if self._motion_robot_centric:
                next_humans = humans_to_robot_frame(robot, next_humans)
            w_m = mask[..., None].to(pred.dtype)
            err_m = pred - next_humans
            err_mw = err_m * w_m
            den = (w_m.sum() * hd).clamp(min=1.0) if motion_norm is None else motion_norm
            loss_m = (err_mw * err_m).sum() / den
            g_hm = self._head_backward(self.motion_head, m_acts, (err_mw * (2.0 * motion_weight / den)).view(b * n, hd))
            g_tops[-1][-1, :, 1 : n + 1] = g_hm.view(b, n, d)  # f_P's graph: the last of the last group
        back, first = [], 0
        for r, g_top in zip(relations, g_tops):  # each group's graphs: a contiguous slice of the stack
            graphs = slice(first, first + g_top.shape[0])
            first = graphs.stop
            back.append(self._relation_backward(r, g_top.view(-1, g_top.shape[2], d), w_a[graphs],
                                                [w[graphs] for w in ws]))
        g_xs = [gx.view(-1, b, gx.shape[1], d) for gx, _, _ in back]
        g_x = _cat_graphs([gx[:, :, : n + 1] for gx in g_xs])  # the robot and human nodes of every graph
        g_wa = _cat_graphs([group_wa for _, group_wa, _ in back])
        g_ws = [_cat_graphs(list(layer)) for layer in zip(*(group_ws for _, _, group_ws in back))]
        grads = self._mlp_backward(f["r_acts"], fr, g_x[:, :, 0, :]) + self._mlp_backward(
            f["h_acts"], fh, g_x[:, :, 1 : n + 1, :].reshape(g, b * n, d)
        )
        self._graph_grads(grads + [g_wa] + g_ws)
        if f["o_acts"] is not None:
            g_o = g_xs[0][:, :, n + 1 :, :].reshape(1, -1, d)
            f_o_grads = self._mlp_backward(f["o_acts"], self._f_o_params(), g_o)
            for param, grad in zip(self._f_o_own_params(), f_o_grads):
                param.grad = grad.view(param.shape)
        return loss_v, loss_m

    @staticmethod
    def _head_forward(head: nn.Sequential, x: torch.Tensor) -> list[torch.Tensor]:
        """[input, output of each Linear (after its ReLU, none after the last)]."""
        lins = _linears(head)
        acts = [x]
        for i, lin in enumerate(lins):
            y = torch.addmm(lin.bias, acts[-1], lin.weight.t())
            acts.append(y.relu_() if i < len(lins) - 1 else y)
        return acts

    @staticmethod
    def _head_backward(head: nn.Sequential, acts: list[torch.Tensor], g: torch.Tensor) -> torch.Tensor:
        """Sets the head's weight and bias grads from g = dLoss/d(output); returns dLoss/d(input)."""
        lins = _linears(head)
        for i in range(len(lins) - 1, -1, -1):
            lins[i].weight.grad = g.t() @ acts[i]
            lins[i].bias.grad = g.sum(0)
            g = g @ lins[i].weight
            if i > 0:
                g = _relu_grad(g, acts[i], 0.0)
        return g

    @staticmethod
    def _mlp_backward(acts: list[Any], params: list[Any], g: torch.Tensor) -> list[Any]:
        """Grads [w1, b1, w2, b2, ...] of a stacked Linear+ReLU stack from g = dLoss/d(last output)
        (a list of per-graph grads for a per-graph first layer)."""
        grads: list[Any] = []
        for i in range(len(params) // 2 - 1, -1, -1):
            g = _relu_grad(g, acts[i + 1], 0.0)
            if isinstance(params[2 * i], list):  # only a first layer (i = 0): no input gradient needed
                w_grad: Any = [g[k].t() @ acts[i][k] for k in range(len(params[2 * i]))]
            else:
                w_grad = torch.bmm(g.transpose(1, 2), acts[i])
            grads = [w_grad, g.sum(1)] + grads
            if i > 0:
                g = torch.bmm(g, params[2 * i])
        return grads
