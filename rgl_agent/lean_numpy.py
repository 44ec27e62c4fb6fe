"""NumPy float32 kernels of the relational-graph value and motion networks for one observation's
search tree (MP-RGL's f_V and f_P, RGL-Linear's value network).

A single decision of MP-RGL-Multistep evaluates 243 successor states with 5 humans. At that size
torch's per-op dispatch (5-10 us) costs more than the arithmetic, while a NumPy ufunc or a small
BLAS product costs 1-3 us. These kernels compute the same function as the modules' own
``forward`` (:mod:`rgl_agent.nets`) on NumPy views of the modules' parameters, for the shape one
observation's search produces: M nodes, each with K robot states that share the node's N humans
(K candidate successors for a value network; the w selected children of a parent for f_P).

What makes them cheap besides NumPy's lower per-op cost:

- only real humans are passed (the caller drops padded slots; a masked softmax over real columns
  equals the plain softmax over the real humans), so there is no mask arithmetic;
- f_V (K = 81): of the relation matrix A = row-softmax(X W_a X^T), X = [x_r; X_h], only the
  robot's row and column depend on the robot state. A human row i is [l_i0(k), L_hh[i, :]] with
  L_hh shared by the node's K states, so its softmax is exp(L_hh[i] - max_i) (once per node)
  times a per-state factor, A_ij(k) = b_ij c_ik / den_ik, and every product of A's human columns
  with node features becomes one shared product scaled per state. The reductions over the node
  axis run over a leading axis (NumPy reduces a short innermost axis slowly): the robot's row of
  A is held as (M, N + 1, K);
- f_P (K = 1 or w) and RGL-Linear (robot-centric human features, nothing shared) evaluate their
  small graphs whole, which takes fewer NumPy calls;
- value networks with obstacle nodes take the observation's real edges; the edges that no robot
  state of a call has within its sensing range are dropped before any feature is computed (a
  conservative distance bound, then the exact range test), so the graphs hold only edges that some
  state sees, and a call with none takes the network's path without obstacle nodes. The graphs
  with obstacle nodes are robot-centric per state and are evaluated whole;
- products larger than OpenBLAS's one-thread bound are split into row blocks
  (:data:`BLAS_THREAD_MNK`).

The arithmetic is float32 throughout, in another order than torch's, so values agree with the
modules to float32 rounding (about 1e-6), not bit for bit.

Parameters are read through NumPy views that share the tensors' memory, so in-place updates
(optimiser steps, ``load_state_dict``) are seen; the MLP weights are also copied into contiguous
W^T arrays, which :meth:`NumpyKernel.refresh` renews (the planner calls it once per search, so
every decision reads the weights as they are then). The views are rebuilt when a parameter's
storage moves (``param.data = ...``, as the fused trainer does): ``refresh`` compares the
parameters' data pointers.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from crowdnav_env.obstacle_geometry import point_segment_distance

from .features import HUMAN_DIM, OBSTACLE_DISTANCE, SELF_DIM, obstacle_features, robot_frame_features
from .lean import mlp_layers
from .nets import MotionNetwork, MPRGLValueNetwork, RelationalGraph, RGLLinearValueNetwork

__all__ = ["NumpyKernel", "NumpyMLP", "NumpyMPRGLValue", "NumpyMotion", "NumpyRGLLinearValue", "numpy_motion",
           "numpy_value"]

_NEG_INF = np.float32(-np.inf)
#: Largest matrix product (rows x in x out multiply-adds) that OpenBLAS, NumPy's BLAS, runs on one
#: thread; larger products here are split into row blocks of at most this size. OpenBLAS would
#: otherwise run them on every core whatever ``torch.set_num_threads`` says, and on a busy machine
#: a thread pool that waits for a core costs milliseconds (measured: median decision 50 ms instead
#: of 1.3 ms at load 9 on 2 cores); the blocks also beat torch's product on these shapes.
BLAS_THREAD_MNK = 65536 * 4


class NumpyMLP:
    """An :func:`~rgl_agent.nets.mlp` on NumPy rows: ``x @ W^T + b`` and an in-place ReLU per layer,
    the products in row blocks that OpenBLAS runs on one thread (see :data:`BLAS_THREAD_MNK`).

    The products read contiguous copies of W^T (about 10% faster than the transposed views):
    :meth:`sync` refreshes them from the parameters and must run whenever the weights may have
    changed (:meth:`NumpyKernel.refresh` does, once per search). ``bind()`` (re)reads the views of
    the parameters; call it whenever their storage may have moved."""

    __slots__ = ("layers", "linears", "views")

    def __init__(self, seq: nn.Sequential) -> None:
        self.linears = mlp_layers(seq)
        self.views: list[np.ndarray] = []
        self.layers: list[tuple[np.ndarray, np.ndarray, bool]] = []
        self.bind()

    def bind(self) -> None:
        self.views = [lin.weight.detach().numpy().T for lin, _ in self.linears]
        self.layers = [(np.ascontiguousarray(wt), lin.bias.detach().numpy(), relu)
                       for wt, (lin, relu) in zip(self.views, self.linears)]

    def sync(self) -> None:
        """Copy the current weights into the contiguous W^T the products read."""
        for view, (wt, _, _) in zip(self.views, self.layers):
            np.copyto(wt, view)

    def parameters(self) -> list[torch.Tensor]:
        return [p for lin, _ in self.linears for p in (lin.weight, lin.bias)]

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """x (..., in) -> (..., out); the leading axes are flattened into one matrix product."""
        lead = x.shape[:-1]
        x = x.reshape(-1, x.shape[-1])
        for wt, b, relu in self.layers:
            x = _rows_matmul(x, wt)
            x += b
            if relu:
                np.maximum(x, 0.0, out=x)
        return x.reshape(*lead, x.shape[-1])


def _matmul(x: np.ndarray, w: np.ndarray) -> np.ndarray:
    """x (..., D) @ w (D, D') as one matrix product over the flattened leading axes."""
    return _rows_matmul(x.reshape(-1, x.shape[-1]), w).reshape(*x.shape[:-1], w.shape[1])


def _rows_matmul(x: np.ndarray, w: np.ndarray) -> np.ndarray:
    """x (R, D) @ w (D, D') in row blocks of at most BLAS_THREAD_MNK multiply-adds each."""
    rows = max(1, BLAS_THREAD_MNK // w.size)
    if x.shape[0] <= rows:
        return x @ w
    out = np.empty((x.shape[0], w.shape[1]), dtype=np.float32)
    for i in range(0, x.shape[0], rows):
        np.matmul(x[i : i + rows], w, out=out[i : i + rows])
    return out


def _check_cpu_float32(module: nn.Module) -> bool:
    return all(p.device.type == "cpu" and p.dtype == torch.float32 for p in module.parameters())


class _Graph:
    """The parts of a two-layer :class:`~rgl_agent.nets.RelationalGraph` shared by f_V and f_P
    (and f_o, the obstacle-node embedding, where the graph has one)."""

    __slots__ = ("f_h", "f_o", "f_r", "graph", "w0", "w1", "wa")

    def __init__(self, graph: RelationalGraph) -> None:
        if graph.num_layers != 2:
            raise ValueError(f"the NumPy relational graph has 2 layers, got {graph.num_layers}")
        self.graph = graph
        self.f_r, self.f_h = NumpyMLP(graph.f_r), NumpyMLP(graph.f_h)
        self.f_o = None if graph.obstacle_dim is None else NumpyMLP(graph.f_o)
        self.bind()

    def mlps(self) -> list[NumpyMLP]:
        return [self.f_r, self.f_h] + ([] if self.f_o is None else [self.f_o])

    def bind(self) -> None:
        for mlp in self.mlps():
            mlp.bind()
        g = self.graph
        self.wa, self.w0, self.w1 = (p.detach().numpy() for p in (g.w_a, g.w[0], g.w[1]))

    def parameters(self) -> list[torch.Tensor]:
        g = self.graph
        return [p for mlp in self.mlps() for p in mlp.parameters()] + [g.w_a, g.w[0], g.w[1]]

    def robot_row_with_obstacles(self, x: np.ndarray, obstacle_real: np.ndarray) -> np.ndarray:
        """The last layer's robot row of G whole graphs with obstacle nodes: x (G, P + O, D) the node
        features [x_r; X_h; X_o] (P = N + 1 robot and human nodes, every human real, then O obstacle
        nodes), obstacle_real (G, O) bool (False: beyond the sensing range of that graph's robot
        state) -> (G, D).

        A = row-softmax(X W_a X^T) over the real columns (a masked obstacle column's logit is -inf,
        its weight exactly 0, as the module's block softmax), H1 = relu(A X W(0)) + X and the robot
        row relu(A[0] H1 W(1)) + H1[0] (the module's robot_row_only).

        A is held transposed, at[g, j, i] = A[g, i, j], so that the softmax's max and sum run over
        axis 1 (NumPy reduces a short innermost axis about 3x slower); products read at's
        transposed views."""
        d = self.wa.shape[0]
        p = x.shape[1] - obstacle_real.shape[1]
        u = _matmul(x, np.concatenate([self.wa, self.w0], axis=1))  # X [W_a | W(0)]
        at = x @ u[..., :d].transpose(0, 2, 1)  # (G, P + O, P + O): logits, column j in row j
        np.copyto(at[:, p:, :], _NEG_INF, where=~obstacle_real[:, :, None])
        at -= at.max(axis=1, keepdims=True)  # every row of A has the robot column: the max is finite
        np.exp(at, out=at)
        at /= at.sum(axis=1, keepdims=True)
        h1 = at.transpose(0, 2, 1) @ u[..., d:]
        np.maximum(h1, 0.0, out=h1)
        h1 += x  # H1 (G, P + O, D)
        r = _matmul((at[:, :, :1].transpose(0, 2, 1) @ h1)[:, 0], self.w1)
        np.maximum(r, 0.0, out=r)
        r += h1[:, 0]
        return r

    def embed(self, robot: np.ndarray, humans: np.ndarray):
        """Node features of M nodes with K robot states each: robot (M, K, 9), humans (M, N, 5)
        -> xr (M, K, D), xh (M, N, D) and their products with [W_a | W(0)], ur (M, K, 2D) and
        uh (M, N, 2D) (one matrix product each; the stacked weight is a fresh copy per call)."""
        xr = self.f_r(robot)
        xh = self.f_h(humans)
        w = np.concatenate([self.wa, self.w0], axis=1)
        return xr, xh, _matmul(xr, w), _matmul(xh, w)

    def relation(self, xr: np.ndarray, xh: np.ndarray, xra: np.ndarray, pha: np.ndarray):
        """The relation matrix A of M nodes with K robot states each, all humans real, from the
        features xr (M, K, D), xh (M, N, D) and their products with W_a, xra and pha. Returns

        - a0 (M, N + 1, K): the robot's row of A (a0[:, j, k]: column j for robot state k);
        - the human rows in factored form, e0, c, den (M, N, K) and b (M, N, N): A_i0(k) =
          e0_ik / den_ik and A_ij(k) = b_ij c_ik / den_ik for the human columns j.
        """
        m, k, _ = xr.shape
        n = xh.shape[1]
        # robot row: softmax over [x_r W_a x_r, x_r W_a x_h] along the node axis (axis 1 here)
        a0 = np.empty((m, n + 1, k), dtype=np.float32)
        a0[:, 0] = np.einsum("mkd,mkd->mk", xra, xr)  # (einsum's out= on this strided slice is slow)
        np.matmul(xh, xra.transpose(0, 2, 1), out=a0[:, 1:])
        a0 -= a0.max(axis=1, keepdims=True)
        np.exp(a0, out=a0)
        a0 /= a0.sum(axis=1, keepdims=True)
        # human rows: [x_h,i W_a x_r, x_h,i W_a x_h]; exp(lhh - its row max) once per node
        e0 = pha @ xr.transpose(0, 2, 1)  # (M, N, K): x_h W_a x_r
        b = pha @ xh.transpose(0, 2, 1)  # (M, N, N): x_h W_a x_h, shared by the K states
        hmax = b.max(axis=2, keepdims=True, initial=_NEG_INF)  # (M, N, 1)
        b -= hmax
        np.exp(b, out=b)
        c = np.maximum(e0, hmax)  # (M, N, K): the row max for each state
        e0 -= c
        np.exp(e0, out=e0)
        np.subtract(hmax, c, out=c)
        np.exp(c, out=c)  # rescales the shared row to this state's max
        den = b.sum(axis=2, keepdims=True) * c
        den += e0
        return a0, e0, c, den, b


class NumpyKernel:
    """Base of the NumPy evaluators of a network made of a relational graph and a head MLP (``net.graph``,
    ``net.head``): holds the module, rebinds the views when storage moves."""

    __slots__ = ("_ptrs", "_params", "module", "usable", "graph", "head")

    def __init__(self, net: nn.Module) -> None:
        self.module = net
        self.graph = _Graph(net.graph)
        self.head = NumpyMLP(net.head)
        self._params = self.graph.parameters() + self.head.parameters()
        self._ptrs = self._pointers()
        self.usable = True

    def _pointers(self) -> tuple[int, ...]:
        return tuple(p.data_ptr() for p in self._params)

    def refresh(self) -> bool:
        """Read the parameters' current values: rebind the NumPy views if any parameter's storage
        moved since the last bind (an optimiser's ``param.data = ...``, ``module.to(...)``), then
        copy the MLP weights (:meth:`NumpyMLP.sync`). Returns whether the kernel can run: False
        once a parameter is no longer float32 on the CPU."""
        ptrs = self._pointers()
        if ptrs != self._ptrs:
            self._ptrs = ptrs
            self.usable = all(p.device.type == "cpu" and p.dtype == torch.float32 for p in self._params)
            if self.usable:
                self.graph.bind()
                self.head.bind()
        if self.usable:
            for mlp in (*self.graph.mlps(), self.head):
                mlp.sync()
        return self.usable

    @property
    def obstacle_nodes(self) -> bool:
        """Whether the network reads obstacle edges (its graph has obstacle nodes)."""
        return self.graph.f_o is not None

    def _maybe_in_range(self, robot: np.ndarray, edges: np.ndarray) -> np.ndarray:
        """(O,) bool: the edges (O, 4) that may be within range of one of the states robot (G, 9), by
        the triangle inequality around the states' mean position c: d(p_g, e) >= d(c, e) - |p_g - c|.
        A cheap, conservative filter (a margin of 1 mm absorbs float32 rounding) before the features."""
        pos = robot[:, 0:2].astype(np.float64)
        centre = pos.mean(axis=0)
        spread = float(np.sqrt(((pos - centre) ** 2).sum(axis=1)).max())
        dist = point_segment_distance(centre[None], edges.astype(np.float64))[0]
        return dist - spread <= self.module.obstacle_range + 1e-3

    def obstacle_nodes_of(self, robot: np.ndarray, edges: np.ndarray | None) -> tuple[np.ndarray, np.ndarray] | None:
        """The obstacle nodes of G robot states robot (G, 9) seeing the real edges (O, 4) (m, world frame)
        of the observation searched: their features (G, O', OBSTACLE_DIM) and which are real (G, O')
        bool (within ``obstacle_range`` m of that state, as :func:`~rgl_agent.nets.obstacle_nodes_of`),
        for the O' edges within range of at least one of the states; None when there is none.

        Edges beyond the range of every state are dropped before the graph is built: they would
        add exact zeros only, and without them a call whose edges are all out of range takes the
        network's path without obstacles, whose values are bit for bit those of no edges."""
        if edges is None or edges.shape[0] == 0:
            return None
        edges = edges[self._maybe_in_range(robot, edges)]
        if edges.shape[0] == 0:
            return None
        feats = obstacle_features(robot, edges[None])  # (G, O, 8)
        real = feats[..., OBSTACLE_DISTANCE] <= self.module.obstacle_range
        seen = real.any(axis=0)
        if not seen.any():
            return None
        if not seen.all():
            feats, real = feats[:, seen], real[:, seen]
        return feats, real


class NumpyMPRGLValue(NumpyKernel):
    """MP-RGL's f_V (:class:`~rgl_agent.nets.MPRGLValueNetwork`) on M nodes x K robot states."""

    __slots__ = ()

    def __call__(self, robot: np.ndarray, humans: np.ndarray, edges: np.ndarray | None = None) -> np.ndarray:
        """robot (M, K, 9), humans (M, N, 5) float32, every human real -> values (M, K); edges (O, 4)
        float32, the real obstacle edges of the observation (every node's), read with obstacle nodes
        only (:meth:`_with_obstacles`).

        Only the robot row of the last layer is needed: relu(A[0] H1 W(1)) + H1[0] with
        H1 = relu(A X W(0)) + X. Its human part sum_i A_0i H1_i is computed without H1's human
        rows: A_0i >= 0 moves inside the ReLU, A_0i relu(A_i0 p_r + g_i q_i) = relu(alpha_i p_r
        + beta_i q_i), and sum_i A_0i x_h,i is one product."""
        if self.obstacle_nodes:
            nodes = self.obstacle_nodes_of(robot.reshape(-1, robot.shape[-1]), edges)
            if nodes is not None:
                return self._with_obstacles(robot, humans, *nodes)
        g = self.graph
        xr, xh, ur, uh = g.embed(robot, humans)
        d = xr.shape[-1]
        a0, e0, c, den, b = g.relation(xr, xh, ur[..., :d], uh[..., :d])
        pr, ph = ur[..., d:], uh[..., d:]  # x_r W(0) (M, K, D), X_h W(0) (M, N, D)
        a00, a0h = a0[:, 0, :, None], a0[:, 1:]  # (M, K, 1), (M, N, K)
        both = a0h.transpose(0, 2, 1) @ np.concatenate([ph, xh], axis=2)  # (M, K, 2D)
        h0 = both[..., :d]
        h0 += a00 * pr
        np.maximum(h0, 0.0, out=h0)
        h0 += xr  # H1[0] (M, K, D)
        q = (b @ ph)[:, :, None, :]  # (M, N, 1, D): sum_j b_ij x_h,j W(0)
        inv = a0h / den
        z = (e0 * inv)[..., None] * pr[:, None, :, :]  # alpha_ik p_r,k
        z += (c * inv)[..., None] * q  # + beta_ik q_i, (M, N, K, D)
        np.maximum(z, 0.0, out=z)
        agg = z.sum(axis=1)  # (M, K, D)
        agg += both[..., d:]
        agg += a00 * h0
        r = _matmul(agg, g.w1)
        np.maximum(r, 0.0, out=r)
        r += h0
        return self.head(r)[..., 0]

    def _with_obstacles(self, robot: np.ndarray, humans: np.ndarray, feats: np.ndarray, real: np.ndarray
                        ) -> np.ndarray:
        """Values (M, K) with obstacle nodes, feats (M K, O, 8) and real (M K, O) from
        :meth:`obstacle_nodes_of`. The obstacle nodes are robot-centric (one set per robot state),
        so nothing is shared between a node's K states but X_h: each of the M K graphs is
        evaluated whole (:meth:`_Graph.robot_row_with_obstacles`)."""
        g = self.graph
        m, k, _ = robot.shape
        n, o = humans.shape[1], feats.shape[1]
        d = g.wa.shape[0]
        x = np.empty((m, k, n + 1 + o, d), dtype=np.float32)
        x[:, :, 0] = g.f_r(robot)
        x[:, :, 1 : n + 1] = g.f_h(humans)[:, None]  # embedded once per node
        x[:, :, n + 1 :] = g.f_o(feats).reshape(m, k, o, d)
        r = g.robot_row_with_obstacles(x.reshape(m * k, n + 1 + o, d), real)
        return self.head(r).reshape(m, k)


class NumpyMotion(NumpyKernel):
    """MP-RGL's f_P (:class:`~rgl_agent.nets.MotionNetwork`) for K robot states per node that
    share the node's humans (the w children of a search node).

    K is small here (1 at the root, w below), so the graphs are evaluated whole, (M K) relation
    matrices of (N + 1) x (N + 1): fewer NumPy calls than the factored form of f_V, where K = 81."""

    __slots__ = ()

    def __call__(self, robot: np.ndarray, humans: np.ndarray) -> np.ndarray:
        """robot (M, K, 9), humans (M, N, 5) float32, every human real -> the humans' next states
        (M, K, N, 5) predicted from each of the K robot states."""
        g = self.graph
        m, k, _ = robot.shape
        n = humans.shape[1]
        if n == 0:
            return np.empty((m, k, 0, humans.shape[-1]), dtype=np.float32)
        xr = g.f_r(robot)  # (M, K, D)
        xh = g.f_h(humans)  # (M, N, D)
        x = np.empty((m, k, n + 1, xr.shape[-1]), dtype=np.float32)  # X of each of the M * K graphs
        x[:, :, 0] = xr
        x[:, :, 1:] = xh[:, None]
        x = x.reshape(m * k, n + 1, -1)
        w = np.concatenate([g.wa, g.w0], axis=1)
        u = _matmul(x, w)  # X [W_a | W(0)]
        d = xr.shape[-1]
        a = u[..., :d] @ x.transpose(0, 2, 1)  # (MK, N + 1, N + 1) logits
        a -= a.max(axis=2, keepdims=True)
        np.exp(a, out=a)
        a /= a.sum(axis=2, keepdims=True)
        h1 = a @ u[..., d:]
        np.maximum(h1, 0.0, out=h1)
        h1 += x  # H1 (MK, N + 1, D)
        h2 = a[:, 1:] @ _matmul(h1, g.w1)  # the last layer's human rows only
        np.maximum(h2, 0.0, out=h2)
        h2 += h1[:, 1:]
        return self.head(h2).reshape(m, k, n, -1)


class NumpyRGLLinearValue(NumpyKernel):
    """RGL-Linear's value network (:class:`~rgl_agent.nets.RGLLinearValueNetwork`) on M nodes x K
    robot states. Its human features are robot-centric, so no node is shared between the states:
    each of the M K graphs is evaluated whole ((N + 1) x (N + 1) relation matrices)."""

    __slots__ = ()

    def __call__(self, robot: np.ndarray, humans: np.ndarray, edges: np.ndarray | None = None) -> np.ndarray:
        """robot (M, K, 9), humans (M, N, 5) float32, every human real -> values (M, K); edges (O, 4):
        as :class:`NumpyMPRGLValue`'s (read with obstacle nodes only)."""
        g = self.graph
        m, k, _ = robot.shape
        n = humans.shape[1]
        states = robot.reshape(m * k, -1)
        nodes = self.obstacle_nodes_of(states, edges) if self.obstacle_nodes else None
        o = 0 if nodes is None else nodes[0].shape[1]
        hs = np.broadcast_to(humans[:, None], (m, k, n, humans.shape[-1])).reshape(m * k, n, humans.shape[-1])
        self_f, human_f = robot_frame_features(states, hs, self.module.unicycle)
        d = g.wa.shape[0]
        x = np.empty((m * k, n + 1 + o, d), dtype=np.float32)
        x[:, 0] = g.f_r(self_f.reshape(m * k, SELF_DIM))
        x[:, 1 : n + 1] = g.f_h(human_f.reshape(m * k, n, HUMAN_DIM))
        if nodes is not None:
            x[:, n + 1 :] = g.f_o(nodes[0])
            return self.head(g.robot_row_with_obstacles(x, nodes[1])).reshape(m, k)
        u = _matmul(x, np.concatenate([g.wa, g.w0], axis=1))  # X [W_a | W(0)]
        a = u[..., :d] @ x.transpose(0, 2, 1)  # (MK, N + 1, N + 1) logits
        a -= a.max(axis=2, keepdims=True)
        np.exp(a, out=a)
        a /= a.sum(axis=2, keepdims=True)
        h1 = a @ u[..., d:]
        np.maximum(h1, 0.0, out=h1)
        h1 += x  # H1 (MK, N + 1, D)
        r = _matmul((a[:, :1] @ h1)[:, 0], g.w1)  # the last layer's robot row only
        np.maximum(r, 0.0, out=r)
        r += h1[:, 0]
        return self.head(r).reshape(m, k)


def numpy_value(net: nn.Module) -> NumpyMPRGLValue | NumpyRGLLinearValue | None:
    """The NumPy evaluator of a value network (with or without obstacle nodes), or None when there
    is none for its type or its parameters are not float32 on the CPU."""
    if not isinstance(net, nn.Module) or not _check_cpu_float32(net):
        return None
    if type(net) is MPRGLValueNetwork and net.graph.num_layers == 2:
        return NumpyMPRGLValue(net)
    if type(net) is RGLLinearValueNetwork and net.graph.num_layers == 2:
        return NumpyRGLLinearValue(net)
    return None


def numpy_motion(net: nn.Module | None) -> NumpyMotion | None:
    """The NumPy evaluator of a motion network, or None (see :func:`numpy_value`)."""
    if type(net) is MotionNetwork and net.graph.num_layers == 2 and _check_cpu_float32(net):
        return NumpyMotion(net)
    return None
