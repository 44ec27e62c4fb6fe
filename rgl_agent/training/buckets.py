"""Shape buckets of a minibatch: each part of it computed at (close to) its own size.

A mix of worlds (:mod:`.worlds`) pads every stored state to the largest crowd of the mix and the
update gathers the minibatch's obstacle nodes to the most any of its states has
(:meth:`~.fused.FusedGraphs.obstacle_nodes`): in the generalist's mix (0 to 15 humans, three worlds
with obstacles) the value graph of every sample of a minibatch has about 48 nodes (1 robot, 15 human
slots, 32 edge slots) where its states have about 10 real ones on average. The relation matrix and
the GCN layers cost per sample about the square of the node count, so the padding is most of an update.

:func:`plan_buckets` sorts a minibatch's samples by the slots they use (humans rounded up to
:data:`HUMAN_SLOT_STEP`, obstacle nodes to :data:`~.fused.OBSTACLE_SLOT_STEP`) and joins neighbouring
shapes into a few buckets, choosing the split that minimises a cost model of the hand-written update
(:class:`BucketCost`: a fixed cost per call plus a cost per sample that grows with its node count).
Each bucket then runs :meth:`~.fused.FusedGraphs.loss_and_grad` with its own padding and the whole
minibatch's loss normalisers, and the buckets' losses and gradients add up to those of the padded
minibatch: masked slots contribute exactly 0 to every sum, so only the order of the float sums differs.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch

__all__ = ["HUMAN_SLOT_STEP", "MIN_HUMAN_SLOTS", "Bucket", "BucketCost", "BucketPlan", "bucketed_loss_and_grad",
           "plan_buckets", "slots_in_use"]

#: A bucket's human slots are a multiple of this many (at most the memory's slots): the worlds of a
#: mix have 0, 5, 10 or 15 humans, so each crowd size of the mix is one shape and no slot is wasted.
HUMAN_SLOT_STEP = 5
#: The fewest human slots of a bucket: states of an empty world keep one masked slot (the graphs'
#: node masks and the motion head are written for N >= 1; one masked node changes no result).
MIN_HUMAN_SLOTS = 1


@dataclass(frozen=True)
class BucketCost:
    """Cost model of one hand-written update call on ``samples`` samples of ``humans`` human and
    ``edges`` obstacle-node slots, in microseconds: ``call`` (+ ``call_obstacles`` with obstacle
    nodes: f_o and the value graph's own relation block) + samples (per_sample + per_human humans +
    per_edge edges). Fitted by hand to the eager update of mp-rgl-rc with obstacle nodes,
    CPU, one thread, b in {10, 50, 100}, humans in {1, 5, 10, 15}, edges in {0, 16, 32}: the time is
    nearly linear in the slots at these sizes (a human slot costs twice an edge slot: it is a node of
    f_P's graph too). Only the ratios matter: they decide when joining two shapes into one bucket beats
    one more call."""

    call: float = 1550.0
    call_obstacles: float = 550.0
    per_sample: float = 8.5
    per_human: float = 3.8
    per_edge: float = 1.6

    def __post_init__(self) -> None:
        for name in ("call", "call_obstacles", "per_sample", "per_human", "per_edge"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not v >= 0:
                raise ValueError(f"BucketCost.{name} must be a number >= 0, got {v!r}")

    def of(self, samples: int, humans: int, edges: int) -> float:
        """The modelled cost (us) of one call on ``samples`` samples of ``humans`` human and
        ``edges`` obstacle-node slots."""
        fixed = self.call + (self.call_obstacles if edges > 0 else 0.0)
        return fixed + samples * (self.per_sample + self.per_human * humans + self.per_edge * edges)


@dataclass(frozen=True)
class Bucket:
    """Rows ``start:stop`` of the minibatch reordered by :attr:`BucketPlan.order`, computed with
    ``humans`` human slots and ``edges`` obstacle-node slots."""

    start: int
    stop: int
    humans: int
    edges: int


@dataclass(frozen=True)
class BucketPlan:
    """order (B,) long: the minibatch's rows sorted by bucket; buckets: consecutive ranges of it."""

    order: torch.Tensor
    buckets: tuple[Bucket, ...]


def slots_in_use(real: torch.Tensor) -> torch.Tensor:
    """real (B, S) bool/0-1 -> (B,) long: one past each row's last real slot (0: none). Slots from
    there on are all masked, so cutting them off changes no result, whether or not the real slots
    are a prefix."""
    if real.shape[1] == 0:
        return torch.zeros(real.shape[0], dtype=torch.long)
    pos = torch.arange(1, real.shape[1] + 1)
    return torch.where(real > 0.5 if real.is_floating_point() else real, pos, 0).amax(dim=1)


def _round_up(x: torch.Tensor, step: int, cap: int) -> torch.Tensor:
    return ((x + step - 1) // step * step).clamp(max=cap)


def plan_buckets(
    humans_used: torch.Tensor, edges_used: torch.Tensor, human_slots: int, edge_slots: int, edge_step: int,
    cost: BucketCost = BucketCost(),
) -> BucketPlan:
    """The buckets of a minibatch whose samples use ``humans_used`` (B,) human and ``edges_used`` (B,)
    obstacle-node slots (:func:`slots_in_use`) of ``human_slots`` and ``edge_slots``: each sample's
    shape is its counts rounded up to :data:`HUMAN_SLOT_STEP` (at least :data:`MIN_HUMAN_SLOTS`) and
    ``edge_step`` (capped at the slots);
    the distinct shapes, sorted by (humans, edges), are split into consecutive runs, each run one
    bucket with the largest humans and edges of its shapes, choosing the split of least modelled
    ``cost`` (exact dynamic programming over the few distinct shapes)."""
    h = _round_up(humans_used, HUMAN_SLOT_STEP, human_slots).clamp(min=min(MIN_HUMAN_SLOTS, human_slots))
    e = _round_up(edges_used, edge_step, edge_slots)
    keys, inverse, counts = torch.unique(h * (edge_slots + 1) + e, return_inverse=True, return_counts=True)
    shapes = [(k // (edge_slots + 1), k % (edge_slots + 1)) for k in keys.tolist()]
    n = counts.tolist()
    k = len(shapes)
    # best[j]: least cost of the first j shapes; cut[j]: where its last run starts
    best, cut = [0.0] + [float("inf")] * k, [0] * (k + 1)
    for j in range(1, k + 1):
        samples, hmax, emax = 0, 0, 0
        for i in range(j - 1, -1, -1):  # last run = shapes i..j-1
            samples += n[i]
            hmax, emax = max(hmax, shapes[i][0]), max(emax, shapes[i][1])
            c = best[i] + cost.of(samples, hmax, emax)
            if c < best[j]:
                best[j], cut[j] = c, i
    runs, j = [], k
    while j > 0:
        runs.append((cut[j], j))
        j = cut[j]
    runs.reverse()
    bucket_of_shape = torch.empty(k, dtype=torch.long)
    buckets, start = [], 0
    for b, (i, j) in enumerate(runs):
        bucket_of_shape[i:j] = b
        size = sum(n[i:j])
        buckets.append(Bucket(start, start + size, max(s[0] for s in shapes[i:j]), max(s[1] for s in shapes[i:j])))
        start += size
    order = torch.argsort(bucket_of_shape[inverse], stable=True)
    return BucketPlan(order, tuple(buckets))


def bucketed_loss_and_grad(
    loss_and_grad: Callable[..., tuple[torch.Tensor, torch.Tensor]], params: Sequence[torch.nn.Parameter],
    plan: BucketPlan, robot: torch.Tensor, humans: torch.Tensor, mask: torch.Tensor, target: torch.Tensor,
    next_humans: torch.Tensor | None, motion_weight: float,
    obstacle_nodes: tuple[torch.Tensor, torch.Tensor] | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The padded minibatch's (value loss, motion loss) and gradients as the sums of ``plan``'s
    buckets' shares. ``loss_and_grad``: :meth:`~.fused.FusedGraphs.loss_and_grad` (or it compiled),
    ``params`` its :meth:`~.fused.FusedGraphs.optimizer_params`, whose ``.grad`` this sets; the other
    arguments as it takes them for the whole minibatch (B rows, padded). Each bucket's rows are cut to
    its human and obstacle-node slots and normalised by the whole minibatch's B and motion-loss
    denominator, so the shares add up to the padded update's losses and gradients."""
    o = plan.order
    robot, humans, mask, target = robot[o], humans[o], mask[o], target[o]
    next_humans = None if next_humans is None else next_humans[o]
    if obstacle_nodes is not None:
        obstacle_nodes = (obstacle_nodes[0][o], obstacle_nodes[1][o])
    # the padded minibatch's denominators (FusedGraphs.loss_and_grad): the value loss is a mean over B,
    # the motion loss a masked mean over every real human row of the minibatch
    value_norm = torch.tensor(float(robot.shape[0]), dtype=target.dtype)
    motion_norm = (mask.sum() * humans.shape[-1]).clamp(min=1.0).to(target.dtype)
    total: list[torch.Tensor | None] = [None] * len(params)
    loss_v = loss_m = None
    for bk in plan.buckets:
        rows, h = slice(bk.start, bk.stop), bk.humans
        # a bucket without obstacle nodes runs the graph without them (the same function): f_o's share is 0
        nodes = None if obstacle_nodes is None or bk.edges == 0 else \
            (obstacle_nodes[0][rows, : bk.edges], obstacle_nodes[1][rows, : bk.edges])
        for p in params:
            p.grad = None
        lv, lm = loss_and_grad(robot[rows], humans[rows, :h], mask[rows, :h], target[rows],
                               None if next_humans is None else next_humans[rows, :h], motion_weight,
                               nodes, value_norm, motion_norm)
        loss_v, loss_m = (lv, lm) if loss_v is None or loss_m is None else (loss_v + lv, loss_m + lm)
        grads = [p.grad for p in params]
        if all(t is not None for t in total) and all(g is not None for g in grads):
            total = list(torch._foreach_add(total, grads))  # one op for every parameter
        else:
            total = [g if t is None else t if g is None else t + g for t, g in zip(total, grads)]
    for p, t in zip(params, total):
        # a parameter no bucket reached (f_o where no state has an edge in range) gets 0, as padded
        p.grad = torch.zeros_like(p) if t is None else t
    if loss_v is None or loss_m is None:
        raise ValueError("bucketed_loss_and_grad: the plan has no buckets (an empty minibatch)")
    return loss_v, loss_m
