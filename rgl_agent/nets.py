"""Networks: the relational graph, MP-RGL's value and motion networks, RGL-Linear and LM-SARL.

Shapes use M for a batch of *nodes* (states whose humans are shared) and K for the robot
states evaluated per node (the candidate actions of a planner node; K = 1 for plain states).
Every value network takes world-frame states (``crowdnav_env`` observation layout, see
:mod:`rgl_agent.features`) and does its own feature transform:

- ``robot``  (M, K, 9): px, py, vx, vy, radius, gx, gy, v_pref, theta;
- ``humans`` (M, N, 5): px, py, vx, vy, radius, the same for the K robot states of a node;
- ``mask``   (M, N): 1.0 real human, 0.0 padding.

and returns values (M, K) plus, from :meth:`explain`, what a visualisation shows (the relation
matrix A, SARL attention weights). Padded humans are excluded from every softmax, mean and sum,
so they change nothing; zero real humans is valid, and so is zero human slots (N = 0): its values
are those of the same state with one masked slot.

With ``obstacle_nodes`` (RGL-Linear's and MP-RGL's value networks) the static obstacle edges of
worlds with obstacles are nodes of the value graph too: ``obstacles`` (M, O, 4) x1, y1, x2, y2
(m, world frame) and ``obstacle_mask`` (M, O) (1.0 real edge, 0.0 padding) are two more, optional
arguments; see :meth:`RelationalGraph.forward_obstacles` and docs/agents.md ("Obstacle nodes").
"""

from __future__ import annotations

import math
from typing import Sequence

import torch
from torch import nn

from crowdnav_env.obstacle_geometry import segment_offsets

from .features import (
    HUMAN_DIM,
    JOINT_DIM,
    LOCAL_MAP_DIM,
    OBSTACLE_DIM,
    OBSTACLE_DISTANCE,
    SELF_DIM,
    humans_from_robot_frame,
    humans_to_robot_frame,
    local_map,
    obstacle_features,
    robot_frame_features,
)

__all__ = [
    "mlp",
    "masked_softmax",
    "RelationalGraph",
    "MPRGLValueNetwork",
    "MotionNetwork",
    "RobotCentricMotionNetwork",
    "RGLLinearValueNetwork",
    "SARLValueNetwork",
    "ROBOT_STATE_DIM",
    "HUMAN_STATE_DIM",
    "GRAPH_INITS",
    "DEFAULT_OBSTACLE_RANGE",
    "check_obstacle_options",
    "init_relational_graphs",
    "obstacle_nodes_in_range",
    "obstacle_nodes_of",
]

ROBOT_STATE_DIM = 9
HUMAN_STATE_DIM = 5
#: Initialisations of the relational graph's W_a and W(l): ``xavier`` (Xavier normal, std
#: sqrt(2 / (2 x_dim)) = 0.18 for x_dim 32; this package's default) or ``normal`` (standard normal,
#: std 1, as RGL's code: ``Parameter(torch.randn(X_dim, X_dim))``).
GRAPH_INITS = ("xavier", "normal")
#: Sensing range of the obstacle nodes in m (robot centre to the nearest point of an edge): an edge
#: farther than this from a robot state is masked out of that state's graph, as padding is.
DEFAULT_OBSTACLE_RANGE = 3.0


def mlp(input_dim: int, dims: Sequence[int], last_relu: bool = False) -> nn.Sequential:
    """Linear layers of the given output sizes with ReLU between them (and after the last one
    if ``last_relu``), as the originals' ``mlp``."""
    layers: list[nn.Module] = []
    sizes = [input_dim, *dims]
    for i in range(len(dims)):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(dims) - 1 or last_relu:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


def masked_softmax(logits: torch.Tensor, real: torch.Tensor) -> torch.Tensor:
    """Softmax over the last axis restricted to ``real`` entries (bool, broadcastable); padded
    entries get exactly 0. A row without any real entry is all 0 (never NaN).

    Written out (max, exp, sum) because ``torch.softmax`` on CPU is several times slower for the
    short rows (N + 1 <= 16) of a small crowd. Rows of length 0 (SARL's attention over zero human
    slots) go to ``torch.softmax`` too: the written-out row max has no element to reduce over."""
    if logits.shape[-1] > 16 or logits.shape[-1] == 0:
        w = torch.softmax(logits.masked_fill(~real, torch.finfo(logits.dtype).min), dim=-1)
        return w * real.to(w.dtype)
    z = logits.masked_fill(~real, torch.finfo(logits.dtype).min)
    e = _masked_exp(z - z.amax(dim=-1, keepdim=True), real)
    return e / e.sum(dim=-1, keepdim=True).clamp(min=torch.finfo(logits.dtype).tiny)


def _masked_exp(shifted: torch.Tensor, real: torch.Tensor) -> torch.Tensor:
    """exp(shifted) where ``real``, exactly 0 elsewhere. The padded entries' exponents are set to 0
    before the exp, not left at about -3.4e38: x86 ``exp`` takes a slow path for arguments below
    about -87 (results in or under the denormal range), 10 to 40 times slower per entry, and graphs
    with many padded obstacle columns spent most of their time there. The result is the same bit
    for bit (a padded entry is multiplied by 0 either way)."""
    return torch.exp(shifted.masked_fill(~real, 0.0)) * real.to(shifted.dtype)


def _node_mask(mask: torch.Tensor) -> torch.Tensor:
    """(..., N) human mask -> (..., N + 1) bool node mask, the robot node (index 0) always real
    (also for N = 0, where the mask has no slot to take the robot column's shape from)."""
    real = mask > 0.5
    return torch.cat([real.new_ones((*real.shape[:-1], 1)), real], dim=-1)


def _block_softmax(
    logits_p: torch.Tensor, real_p: torch.Tensor, logits_o: torch.Tensor, real_o: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Row softmax over two column blocks (people, obstacles) restricted to their real entries
    (bool masks, broadcastable), returned as the two blocks of the weights.

    Written so that obstacle columns that are all masked (or absent, zero columns) leave the people
    block bit for bit as without them: the row max takes max(m_p, lowest) = m_p, the denominator
    adds an exact 0 (every people row has the always-real robot column, so m_p is finite and the
    denominator >= 1)."""
    low = torch.finfo(logits_p.dtype).min
    zp = logits_p.masked_fill(~real_p, low)
    zo = logits_o.masked_fill(~real_o, low)
    top = zp.amax(dim=-1, keepdim=True)
    if zo.shape[-1]:
        top = torch.maximum(top, zo.amax(dim=-1, keepdim=True))
    ep = _masked_exp(zp - top, real_p)
    eo = _masked_exp(zo - top, real_o)
    den = ep.sum(dim=-1, keepdim=True) + eo.sum(dim=-1, keepdim=True)
    return ep / den, eo / den


class RelationalGraph(nn.Module):
    """The relational graph model of MP-RGL (paper section III-B; docs/agents.md).

    X = [f_r(robot); f_h(humans)] (N + 1 nodes, x_dim features), relation matrix
    A = row-softmax(X W_a X^T) (embedded Gaussian; padded humans' columns excluded), then
    ``num_layers`` GCN layers H(l+1) = relu(A H(l) W(l)) + H(l) with H(0) = X.
    f_r: robot_dim -> 64 -> x_dim, f_h: human_dim -> 64 -> x_dim (ReLU after each layer).
    ``obstacle_dim``: also f_o: obstacle_dim -> 64 -> x_dim, the embedding of obstacle-edge nodes
    (:meth:`forward_obstacles`); None (the paper's graph) has no f_o and the same parameters.
    """

    def __init__(self, robot_dim: int, human_dim: int, x_dim: int = 32, hidden: int = 64, num_layers: int = 2,
                 obstacle_dim: int | None = None) -> None:
        super().__init__()
        self.robot_dim, self.human_dim, self.x_dim, self.num_layers = robot_dim, human_dim, x_dim, num_layers
        self.f_r = mlp(robot_dim, [hidden, x_dim], last_relu=True)
        self.f_h = mlp(human_dim, [hidden, x_dim], last_relu=True)
        self.w_a = nn.Parameter(torch.empty(x_dim, x_dim))
        self.w = nn.ParameterList([nn.Parameter(torch.empty(x_dim, x_dim)) for _ in range(num_layers)])
        self.init_relation_weights("xavier")
        # drawn last, so that the graph's other parameters are those of the graph without obstacle nodes
        self.obstacle_dim = obstacle_dim
        if obstacle_dim is not None:
            self.f_o = mlp(obstacle_dim, [hidden, x_dim], last_relu=True)

    def forward_obstacles(
        self, robot: torch.Tensor, humans: torch.Tensor, mask: torch.Tensor, obstacles: torch.Tensor,
        obstacle_real: torch.Tensor, robot_row_only: bool = False,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The graph with obstacle nodes: X = [f_r(robot); f_h(humans); f_o(obstacles)].

        robot (*L, robot_dim); humans (*Lh, N, human_dim), mask (*Lh, N) as in :meth:`forward`;
        obstacles (*L, O, obstacle_dim) edge features and obstacle_real (*L, O) bool (False: padding
        or beyond the sensing range), O >= 0. The obstacle nodes join A and every layer's message
        passing like humans. Returns H of the robot and human nodes (*L, N + 1, x_dim) (the robot
        row (*L, 1, x_dim) when ``robot_row_only``) and A (*L, N + 1 + O, N + 1 + O).

        The robot and human rows and the obstacle rows are separate products, and the obstacle
        columns enter as added blocks (:func:`_block_softmax`, A_po H_o W): masked obstacles add
        exact zeros, so with every obstacle masked (far away) the result equals O = 0 bit for bit."""
        lead = robot.shape[:-1]
        xh = self.f_h(humans)
        xp = torch.cat([self.f_r(robot)[..., None, :], xh.expand(*lead, *xh.shape[-2:])], dim=-2)  # (*L, N+1, x)
        xo = self.f_o(obstacles)  # (*L, O, x)
        real_p = _node_mask(mask)[..., None, :]  # (*Lh, 1, N+1)
        real_o = obstacle_real[..., None, :]  # (*L, 1, O)
        qp, qo = xp @ self.w_a, xo @ self.w_a
        xpt, xot = xp.transpose(-1, -2), xo.transpose(-1, -2)
        a_pp, a_po = _block_softmax(qp @ xpt, real_p, qp @ xot, real_o)
        a_op, a_oo = _block_softmax(qo @ xpt, real_p, qo @ xot, real_o)
        hp, ho = xp, xo
        for i, w in enumerate(self.w):
            last = i == self.num_layers - 1
            if robot_row_only and last:
                hp = torch.relu(a_pp[..., :1, :] @ (hp @ w) + a_po[..., :1, :] @ (ho @ w)) + hp[..., :1, :]
                continue
            wp, wo = hp @ w, ho @ w
            if not last:  # the obstacle rows of the last layer feed nothing
                ho = torch.relu(a_op @ wp + a_oo @ wo) + ho
            hp = torch.relu(a_pp @ wp + a_po @ wo) + hp
        a = torch.cat([torch.cat([a_pp.expand(*lead, *a_pp.shape[-2:]), a_po], dim=-1),
                       torch.cat([a_op.expand(*lead, *a_op.shape[-2:]), a_oo], dim=-1)], dim=-2)
        return hp, a

    @torch.no_grad()
    def init_relation_weights(self, scheme: str, generator: torch.Generator | None = None) -> None:
        """Re-draw W_a and every W(l) by ``scheme`` (one of :data:`GRAPH_INITS`); f_r and f_h keep
        their weights."""
        if scheme not in GRAPH_INITS:
            raise ValueError(f"graph init must be one of {list(GRAPH_INITS)}, got {scheme!r}")
        for p in (self.w_a, *self.w):
            if scheme == "xavier":
                fan_in, fan_out = p.shape
                p.normal_(0.0, (2.0 / (fan_in + fan_out)) ** 0.5, generator=generator)
            else:
                p.normal_(0.0, 1.0, generator=generator)

    def forward(
        self, robot: torch.Tensor, humans: torch.Tensor, mask: torch.Tensor, robot_row_only: bool = False
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """robot: (*L, robot_dim); humans: (*Lh, N, human_dim) and mask (*Lh, N) with Lh
        broadcastable to L (humans shared by several robot states are embedded once).

        Returns H (*L, N + 1, x_dim) (only the robot row, (*L, 1, x_dim), when
        ``robot_row_only``: the value heads need nothing else, and the last layer's other rows
        do not influence it) and A (*L, N + 1, N + 1), rows summing to 1 over real nodes.
        """
        lead = robot.shape[:-1]
        xr = self.f_r(robot)[..., None, :]  # (*L, 1, x)
        xh = self.f_h(humans)  # (*Lh, N, x)
        xh = xh.expand(*lead, *xh.shape[-2:])
        x = torch.cat([xr, xh], dim=-2)  # (*L, N+1, x)
        logits = (x @ self.w_a) @ x.transpose(-1, -2)
        real = _node_mask(mask)[..., None, :]  # (*Lh, 1, N+1)
        a = masked_softmax(logits, real)
        h = x
        for i, w in enumerate(self.w):
            if robot_row_only and i == self.num_layers - 1:
                h = torch.relu((a[..., :1, :] @ h) @ w) + h[..., :1, :]
            else:
                h = torch.relu(a @ (h @ w)) + h
        return h, a

    def robot_row_shared(self, robot: torch.Tensor, humans: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """The last layer's robot row for K robot states sharing one set of humans per node.

        robot (M, K, robot_dim), humans (M, N, human_dim), mask (M, N) -> (M, K, x_dim).
        Equals ``forward(robot, humans[:, None], mask[:, None], robot_row_only=True)[0][..., 0, :]``
        (the relation matrix is still computed exactly for every robot state; only products that
        do not involve the robot are computed once per node):
        X_h W_a, X_h W_a X_h^T and X_h W(0) once per node; the robot's logits row and column by one
        batched product per node; A (X W(0)) as a rank-one robot term plus one batched product
        per node. Requires ``num_layers == 2``.
        """
        if self.num_layers != 2:
            return self.forward(robot, humans[:, None], mask[:, None], robot_row_only=True)[0][..., 0, :]
        m, k, _ = robot.shape
        w0, w1 = self.w[0], self.w[1]
        xr = self.f_r(robot)  # (M, K, D)
        xh = self.f_h(humans)  # (M, N, D)
        n = xh.shape[1]
        ph = xh @ self.w_a  # (M, N, D)
        xra = xr @ self.w_a  # (M, K, D)
        xht = xh.transpose(1, 2)  # (M, D, N)
        rr = (xra * xr).sum(dim=-1, keepdim=True)  # (M, K, 1): x_r W_a x_r
        rh = xra @ xht  # (M, K, N): x_r W_a x_h
        hr = xr @ ph.transpose(1, 2)  # (M, K, N): x_h W_a x_r
        hh = ph @ xht  # (M, N, N)
        row0 = torch.cat([rr, rh], dim=-1)[:, :, None, :]  # (M, K, 1, N+1)
        rows_h = torch.cat([hr[..., None], hh[:, None].expand(m, k, n, n)], dim=-1)  # (M, K, N, N+1)
        logits = torch.cat([row0, rows_h], dim=2)  # (M, K, N+1, N+1)
        a = masked_softmax(logits, _node_mask(mask)[:, None, None, :])
        # layer 1, all rows: A (X W0) = A[:, 0] (x_r W0) + A[:, 1:] (X_h W0); in-place steps
        # are on fresh intermediates whose values autograd does not keep
        t = (a[..., 1:].reshape(m, k * (n + 1), n) @ (xh @ w0)).view(m, k, n + 1, -1)
        t = t.addcmul_(a[..., :1], (xr @ w0)[:, :, None, :]).relu_()  # relu(A X W0), (M, K, N+1, D)
        # layer 2, robot row only: A[0] H1 with H1 = relu(A X W0) + X
        a0 = a[..., 0, :]  # (M, K, N+1)
        agg = (a0[..., None] * t).sum(dim=2) + a0[..., :1] * xr + a0[..., 1:] @ xh  # (M, K, D)
        return torch.relu(agg @ w1) + t[..., 0, :] + xr


def init_relational_graphs(module: nn.Module, scheme: str, generator: torch.Generator | None = None) -> int:
    """:meth:`RelationalGraph.init_relation_weights` on every relational graph inside ``module``
    (in module order, one generator); returns how many graphs it re-drew."""
    graphs = [m for m in module.modules() if isinstance(m, RelationalGraph)]
    for g in graphs:
        g.init_relation_weights(scheme, generator)
    return len(graphs)


def check_obstacle_options(obstacle_nodes: bool, obstacle_range: float) -> tuple[bool, float]:
    """The validated (obstacle_nodes, obstacle_range in m) of a value network; ValueError otherwise."""
    if not isinstance(obstacle_nodes, bool):
        raise ValueError(f"obstacle_nodes must be True or False, got {obstacle_nodes!r}")
    if (isinstance(obstacle_range, bool) or not isinstance(obstacle_range, (int, float))
            or not (math.isfinite(obstacle_range) and obstacle_range > 0)):
        raise ValueError(f"obstacle_range must be a finite number > 0 (m), got {obstacle_range!r}")
    return obstacle_nodes, float(obstacle_range)


def obstacle_nodes_of(
    robot: torch.Tensor, obstacles: torch.Tensor | None, obstacle_mask: torch.Tensor | None, obstacle_range: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """The obstacle nodes of K robot states per node: robot (M, K, 9), obstacles (M, O, 4) edges
    x1, y1, x2, y2 (m, world frame) and obstacle_mask (M, O), or both None (no obstacles: O = 0).

    Returns the edge features (M, K, O, OBSTACLE_DIM) (:func:`~rgl_agent.features.obstacle_features`)
    and which are real (M, K, O) bool: a real edge (mask > 0.5) within ``obstacle_range`` m of the
    robot state (centre to the edge's nearest point)."""
    m, k, _ = robot.shape
    if (obstacles is None) != (obstacle_mask is None):
        raise ValueError("obstacles and obstacle_mask must be given together")
    if obstacles is None:
        return robot.new_zeros((m, k, 0, OBSTACLE_DIM)), torch.zeros((m, k, 0), dtype=torch.bool, device=robot.device)
    o = obstacles.shape[1]
    # every size named (no -1): a reshape cannot infer one from 0 elements (O = 0)
    edges = obstacles[:, None].expand(m, k, o, obstacles.shape[-1]).reshape(m * k, o, obstacles.shape[-1])
    feats = obstacle_features(robot.reshape(m * k, -1), edges).view(m, k, o, OBSTACLE_DIM)
    real = (obstacle_mask > 0.5)[:, None, :] & (feats[..., OBSTACLE_DISTANCE] <= obstacle_range)
    return feats, real


def obstacle_nodes_in_range(
    robot: torch.Tensor, obstacles: torch.Tensor | None, obstacle_mask: torch.Tensor | None, obstacle_range: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """The obstacle nodes of :func:`obstacle_nodes_of` with the masked-out edges left out: each robot
    state's real edges within ``obstacle_range`` m, gathered into the first slots in their row order,
    O' = the most any state has (states with fewer have masked slots after theirs).

    robot (M, K, 9), obstacles (M, O, 4), obstacle_mask (M, O) (or both None) -> features
    (M, K, O', OBSTACLE_DIM) and real (M, K, O') bool; O' = 0 where no state has an edge in range.
    A graph's masked nodes get weight exactly 0, so a graph of these nodes has the values of one of
    :func:`obstacle_nodes_of`'s to float rounding (the order of the sums differs). The features are
    computed for the O' gathered edges only: the planner's lean path
    (:class:`~rgl_agent.lean.LeanObstacleValue`), where most edges of a world are beyond the range
    of a robot state."""
    m, k, _ = robot.shape
    if (obstacles is None) != (obstacle_mask is None):
        raise ValueError("obstacles and obstacle_mask must be given together")
    if obstacles is None or obstacles.shape[1] == 0:
        return obstacle_nodes_of(robot, None, None, obstacle_range)
    offset = segment_offsets(robot[:, :, None, 0:2], obstacles[:, None])  # (M, K, O, 2), as obstacle_features
    dist = torch.sqrt(offset[..., 0] ** 2 + offset[..., 1] ** 2)
    real = (obstacle_mask > 0.5)[:, None, :] & (dist <= obstacle_range)  # (M, K, O)
    count = int(real.sum(dim=-1).max())
    if count == 0:
        return obstacle_nodes_of(robot, None, None, obstacle_range)
    order = torch.argsort((~real).to(torch.int8), dim=-1, stable=True)[..., :count]  # real edges first
    o = obstacles.shape[1]
    edges = obstacles[:, None].expand(m, k, o, obstacles.shape[-1]).gather(2, order[..., None].expand(m, k, count, 4))
    feats = obstacle_features(robot.reshape(m * k, -1), edges.reshape(m * k, count, -1)).view(m, k, count, OBSTACLE_DIM)
    return feats, real.gather(2, order)


class _ObstacleOptions:
    """The obstacle-node settings shared by the value networks that can have them."""

    obstacle_nodes: bool = False
    obstacle_range: float = DEFAULT_OBSTACLE_RANGE

    def _set_obstacle_options(self, obstacle_nodes: bool, obstacle_range: float) -> int | None:
        """Store the validated options; returns the graph's ``obstacle_dim`` (None without nodes)."""
        self.obstacle_nodes, self.obstacle_range = check_obstacle_options(obstacle_nodes, obstacle_range)
        return OBSTACLE_DIM if self.obstacle_nodes else None


class MPRGLValueNetwork(_ObstacleOptions, nn.Module):
    """f_V of MP-RGL: relational graph on raw world-frame states, value head on the robot row
    (32 -> 32 -> 100 -> 100 -> 1, RGL's code). ``obstacle_nodes``: obstacle edges within
    ``obstacle_range`` m are nodes of the graph too (robot-centric edge features, f_o)."""

    def __init__(self, x_dim: int = 32, value_dims: Sequence[int] = (32, 100, 100, 1), obstacle_nodes: bool = False,
                 obstacle_range: float = DEFAULT_OBSTACLE_RANGE) -> None:
        nn.Module.__init__(self)
        obstacle_dim = self._set_obstacle_options(obstacle_nodes, obstacle_range)
        self.graph = RelationalGraph(ROBOT_STATE_DIM, HUMAN_STATE_DIM, x_dim, obstacle_dim=obstacle_dim)
        self.head = mlp(x_dim, value_dims)

    def forward(self, robot: torch.Tensor, humans: torch.Tensor, mask: torch.Tensor,
                obstacles: torch.Tensor | None = None, obstacle_mask: torch.Tensor | None = None) -> torch.Tensor:
        """robot (M, K, 9), humans (M, N, 5), mask (M, N) -> values (M, K); obstacles (M, O, 4),
        obstacle_mask (M, O): read only with ``obstacle_nodes`` (ignored otherwise)."""
        if not self.obstacle_nodes:
            return self.head(self.graph.robot_row_shared(robot, humans, mask))[..., 0]
        feats, real = obstacle_nodes_of(robot, obstacles, obstacle_mask, self.obstacle_range)
        h, _ = self.graph.forward_obstacles(robot, humans[:, None], mask[:, None], feats, real, robot_row_only=True)
        return self.head(h[..., 0, :])[..., 0]

    def explain(self, robot: torch.Tensor, humans: torch.Tensor, mask: torch.Tensor,
                obstacles: torch.Tensor | None = None, obstacle_mask: torch.Tensor | None = None
                ) -> dict[str, torch.Tensor]:
        """robot (B, 9), humans (B, N, 5), mask (B, N) -> {"value": (B,), "relation": (B, N+1, N+1)};
        with obstacle nodes the relation is (B, N+1+O, N+1+O), the obstacle nodes last."""
        if self.obstacle_nodes:
            feats, real = obstacle_nodes_of(robot[:, None], obstacles, obstacle_mask, self.obstacle_range)
            h, a = self.graph.forward_obstacles(robot, humans, mask, feats[:, 0], real[:, 0], robot_row_only=True)
        else:
            h, a = self.graph(robot, humans, mask, robot_row_only=True)
        return {"value": self.head(h[..., 0, :])[..., 0], "relation": a}


class MotionNetwork(nn.Module):
    """f_P of MP-RGL: its own relational graph (not shared with f_V) and a motion head
    (32 -> 64 -> 5) predicting every human's next (px, py, vx, vy, radius) from its node feature."""

    def __init__(self, x_dim: int = 32, motion_dims: Sequence[int] = (64, HUMAN_STATE_DIM)) -> None:
        super().__init__()
        self.graph = RelationalGraph(ROBOT_STATE_DIM, HUMAN_STATE_DIM, x_dim)
        self.head = mlp(x_dim, motion_dims)

    def forward(
        self, robot: torch.Tensor, humans: torch.Tensor, mask: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """robot (M, 9), humans (M, N, 5), mask (M, N) -> (next humans (M, N, 5), A (M, N+1, N+1)).

        Rows of padded humans are returned unchanged (their prediction is meaningless)."""
        h, a = self.graph(robot, humans, mask)
        pred = self.head(h[..., 1:, :])
        return torch.where(mask[..., None] > 0.5, pred, humans), a

    def prediction_and_target(
        self, robot: torch.Tensor, humans: torch.Tensor, mask: torch.Tensor, next_humans: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(prediction, target) (B, N, 5) of the motion loss, in the frame the network predicts in:
        here the world frame, so the target is ``next_humans`` (the true next world-frame states)."""
        return self(robot, humans, mask)[0], next_humans


class RobotCentricMotionNetwork(nn.Module):
    """f_P on the robot-centric frame: the same relational graph and motion head sizes as
    :class:`MotionNetwork`, but its nodes read the robot-centric features of
    :func:`~rgl_agent.features.robot_frame_features` (robot node: 6 self features; human nodes:
    7 features each) and the head predicts every human's next (px', py', vx', vy', radius) in the
    robot-centric frame of the *current* state (origin at the robot, x axis towards its goal).

    :meth:`forward` maps the prediction back to the world frame for the planner, so the network
    is a drop-in for :class:`MotionNetwork`; its output does not depend on where the world's
    origin is or how the world is rotated (up to float rounding)."""

    def __init__(
        self, x_dim: int = 32, motion_dims: Sequence[int] = (64, HUMAN_STATE_DIM), unicycle: bool = False
    ) -> None:
        super().__init__()
        self.unicycle = unicycle
        self.graph = RelationalGraph(SELF_DIM, HUMAN_DIM, x_dim)
        self.head = mlp(x_dim, motion_dims)

    def features(self, robot: torch.Tensor, humans: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """robot (B, 9), humans (B, N, 5) -> the graph's node inputs: self (B, 6), humans (B, N, 7)."""
        return robot_frame_features(robot, humans, self.unicycle)

    def forward_frame(
        self, robot: torch.Tensor, humans: torch.Tensor, mask: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """robot (M, 9), humans (M, N, 5), mask (M, N) -> (next humans in the robot-centric frame of
        ``robot`` (M, N, 5), A (M, N+1, N+1)). Padded rows hold meaningless predictions."""
        self_f, human_f = self.features(robot, humans)
        h, a = self.graph(self_f, human_f, mask)
        return self.head(h[..., 1:, :]), a

    def forward(
        self, robot: torch.Tensor, humans: torch.Tensor, mask: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """As :meth:`MotionNetwork.forward`: world-frame next humans (M, N, 5) and A; rows of padded
        humans are returned unchanged."""
        pred, a = self.forward_frame(robot, humans, mask)
        return torch.where(mask[..., None] > 0.5, humans_from_robot_frame(robot, pred), humans), a

    def prediction_and_target(
        self, robot: torch.Tensor, humans: torch.Tensor, mask: torch.Tensor, next_humans: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(prediction, target) (B, N, 5) of the motion loss in the robot-centric frame of ``robot``
        (the frame the head predicts in): the target is ``next_humans`` (true next world-frame
        states) expressed in that frame. A rigid change of frame keeps squared position and
        velocity errors, so this loss equals the world-frame one up to rounding."""
        return self.forward_frame(robot, humans, mask)[0], humans_to_robot_frame(robot, next_humans)


class RGLLinearValueNetwork(_ObstacleOptions, nn.Module):
    """RGL-Linear's value network: the relational graph on robot-centric features (robot node
    6 self features, human nodes 7 features each, :func:`~rgl_agent.features.robot_frame_features`)
    and the value head 32 -> 32 -> 100 -> 100 -> 1 on the robot row. ``obstacle_nodes``: as
    :class:`MPRGLValueNetwork`."""

    def __init__(self, x_dim: int = 32, value_dims: Sequence[int] = (32, 100, 100, 1), unicycle: bool = False,
                 obstacle_nodes: bool = False, obstacle_range: float = DEFAULT_OBSTACLE_RANGE) -> None:
        nn.Module.__init__(self)
        self.unicycle = unicycle
        obstacle_dim = self._set_obstacle_options(obstacle_nodes, obstacle_range)
        self.graph = RelationalGraph(SELF_DIM, HUMAN_DIM, x_dim, obstacle_dim=obstacle_dim)
        self.head = mlp(x_dim, value_dims)

    def node_features(self, robot: torch.Tensor, humans: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The graph's robot-centric node inputs of K robot states per node: robot (M, K, 9), humans
        (M, N, 5) -> self features (M, K, 6), human features (M, K, N, 7)."""
        m, k, _ = robot.shape
        n = humans.shape[1]
        r = robot.reshape(m * k, -1)
        # every size named (no -1): a reshape cannot infer one from 0 elements (N = 0)
        hs = humans[:, None].expand(m, k, n, humans.shape[-1]).reshape(m * k, n, humans.shape[-1])
        self_f, human_f = robot_frame_features(r, hs, self.unicycle)
        return self_f.view(m, k, SELF_DIM), human_f.view(m, k, n, HUMAN_DIM)

    def forward(self, robot: torch.Tensor, humans: torch.Tensor, mask: torch.Tensor,
                obstacles: torch.Tensor | None = None, obstacle_mask: torch.Tensor | None = None) -> torch.Tensor:
        """robot (M, K, 9), humans (M, N, 5), mask (M, N) -> values (M, K); obstacles (M, O, 4),
        obstacle_mask (M, O): read only with ``obstacle_nodes`` (ignored otherwise)."""
        self_f, human_f = self.node_features(robot, humans)
        if not self.obstacle_nodes:
            h, _ = self.graph(self_f, human_f, mask[:, None], robot_row_only=True)
        else:
            feats, real = obstacle_nodes_of(robot, obstacles, obstacle_mask, self.obstacle_range)
            h, _ = self.graph.forward_obstacles(self_f, human_f, mask[:, None], feats, real, robot_row_only=True)
        return self.head(h[..., 0, :])[..., 0]

    def explain(self, robot: torch.Tensor, humans: torch.Tensor, mask: torch.Tensor,
                obstacles: torch.Tensor | None = None, obstacle_mask: torch.Tensor | None = None
                ) -> dict[str, torch.Tensor]:
        """robot (B, 9) ... -> {"value": (B,), "relation": (B, N+1, N+1)} (with obstacle nodes
        (B, N+1+O, N+1+O), the obstacle nodes last)."""
        self_f, human_f = self.node_features(robot[:, None], humans)
        if self.obstacle_nodes:
            feats, real = obstacle_nodes_of(robot[:, None], obstacles, obstacle_mask, self.obstacle_range)
            h, a = self.graph.forward_obstacles(self_f[:, 0], human_f[:, 0], mask, feats[:, 0], real[:, 0],
                                                robot_row_only=True)
        else:
            h, a = self.graph(self_f[:, 0], human_f[:, 0], mask, robot_row_only=True)
        return {"value": self.head(h[..., 0, :])[..., 0], "relation": a}


class SARLValueNetwork(nn.Module):
    """LM-SARL's value network (CN): per-human MLP embeddings of [13 robot-centric features,
    48 local-map values], attention pooling against the mean embedding, value MLP on
    [6 robot self features, pooled feature].

    Sizes: mlp1 (150, 100) (ReLU after both), mlp2 (100, 50), attention (100, 100, 1) on
    [mlp1 output, mean mlp1 output], value (150, 100, 100, 1) on 6 + 50 inputs.
    ``with_local_map=False`` gives plain SARL (13 inputs per human).
    """

    def __init__(
        self,
        mlp1_dims: Sequence[int] = (150, 100),
        mlp2_dims: Sequence[int] = (100, 50),
        attention_dims: Sequence[int] = (100, 100, 1),
        value_dims: Sequence[int] = (150, 100, 100, 1),
        with_local_map: bool = True,
        unicycle: bool = False,
    ) -> None:
        super().__init__()
        self.with_local_map, self.unicycle = with_local_map, unicycle
        input_dim = JOINT_DIM + (LOCAL_MAP_DIM if with_local_map else 0)
        self.mlp1 = mlp(input_dim, mlp1_dims, last_relu=True)
        self.mlp2 = mlp(mlp1_dims[-1], mlp2_dims)
        self.attention = mlp(2 * mlp1_dims[-1], attention_dims)
        self.mlp3 = mlp(SELF_DIM + mlp2_dims[-1], value_dims)

    def _core(
        self, robot: torch.Tensor, humans: torch.Tensor, mask: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """robot (M, K, 9), humans (M, N, 5), mask (M, N) -> (values (M, K), weights (M, K, N))."""
        m, k, _ = robot.shape
        n = humans.shape[1]
        r = robot.reshape(m * k, -1)
        # every size named (no -1): a reshape cannot infer one from 0 elements (N = 0)
        hs = humans[:, None].expand(m, k, n, humans.shape[-1]).reshape(m * k, n, humans.shape[-1])
        self_f, human_f = robot_frame_features(r, hs, self.unicycle)
        self_f, human_f = self_f.view(m, k, SELF_DIM), human_f.view(m, k, n, HUMAN_DIM)
        parts = [self_f[:, :, None, :].expand(m, k, n, SELF_DIM), human_f]
        if self.with_local_map:
            lm = local_map(humans, mask)  # (M, N, 48): once per node, shared by its K robot states
            parts.append(lm[:, None].expand(m, k, n, LOCAL_MAP_DIM))
        e1 = self.mlp1(torch.cat(parts, dim=-1))  # (M, K, N, 100)
        e2 = self.mlp2(e1)  # (M, K, N, 50)
        real = (mask > 0.5)[:, None, :]  # (M, 1, N)
        realf = real.to(e1.dtype)[..., None]
        count = realf.sum(dim=-2, keepdim=True).clamp(min=1.0)
        mean = (e1 * realf).sum(dim=-2, keepdim=True) / count  # masked mean over real humans
        scores = self.attention(torch.cat([e1, mean.expand_as(e1)], dim=-1))[..., 0]  # (M, K, N)
        weights = masked_softmax(scores, real)  # no real human: all 0
        pooled = (weights[..., None] * e2).sum(dim=-2)  # (M, K, 50)
        value = self.mlp3(torch.cat([self_f, pooled], dim=-1))[..., 0]
        return value, weights

    def forward(self, robot: torch.Tensor, humans: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        return self._core(robot, humans, mask)[0]

    def explain(self, robot: torch.Tensor, humans: torch.Tensor, mask: torch.Tensor) -> dict[str, torch.Tensor]:
        """robot (B, 9) ... -> {"value": (B,), "attention": (B, N), 0 for padded humans}."""
        v, w = self._core(robot[:, None], humans, mask)
        return {"value": v[:, 0], "attention": w[:, 0]}
