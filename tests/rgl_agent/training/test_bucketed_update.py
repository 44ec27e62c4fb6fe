"""Shape buckets (:mod:`rgl_agent.training.buckets`): a mixed minibatch computed bucket by bucket gives
the padded update's losses and gradients (float64 to 1e-10, float32 to 1e-5 relative), a minibatch of
one shape runs the padded update unchanged, a seeded run on a tiny mix of worlds trains as padded, and
compiled (slow) the buckets' batch dim is dynamic: new bucket sizes of known shapes compile nothing."""

from __future__ import annotations

import pytest
import torch

from rgl_agent.nets import RGLLinearValueNetwork, RobotCentricMotionNetwork
from rgl_agent.training import TrainConfig, Trainer
from rgl_agent.training.buckets import BucketCost, bucketed_loss_and_grad, plan_buckets, slots_in_use
from rgl_agent.training.config import TrainConfigError
from rgl_agent.training.fused import OBSTACLE_SLOT_STEP, FusedGraphs

#: rgl-linear (RGL-Linear's value network alone) and mp-rgl-rc (robot-centric f_V beside the robot-centric f_P)
PAIRS = {"rgl-linear": (RGLLinearValueNetwork, None), "mp-rgl-rc": (RGLLinearValueNetwork, RobotCentricMotionNetwork)}
N, E = 15, 24  # human slots, edge slots
#: real humans of each state of the minibatch: an empty world (0), a bucket of one (15), 5 and 10 humans
HUMANS = [0, 0, 0, 5, 5, 5, 5, 5, 5, 5, 10, 10, 10, 10, 15]
#: real edges of each state (the 5-human states of a world with obstacles), all within range
EDGES = [0, 0, 0, 0, 0, 3, 3, 9, 9, 20, 0, 0, 0, 0, 0]
#: one call per distinct shape: every shape its own bucket (the default cost joins some)
EVERY_SHAPE = BucketCost(call=0.0, call_obstacles=0.0)


def _nets(pair: str, obstacle_nodes: bool, dtype: torch.dtype):
    value_cls, motion_cls = PAIRS[pair]
    torch.manual_seed(5)
    value = value_cls(obstacle_nodes=obstacle_nodes).to(dtype)
    return value, None if motion_cls is None else motion_cls().to(dtype)


def _minibatch(obstacles: bool, dtype: torch.dtype):
    """The states of :data:`HUMANS` / :data:`EDGES`, padded to N human and E edge slots; the 10-human
    states' real humans are not a prefix of the slots (slot 2 of their 10 masked)."""
    g = torch.Generator().manual_seed(11)
    b = len(HUMANS)
    robot = torch.randn(b, 9, generator=g, dtype=dtype)
    robot[:, 4], robot[:, 7] = 0.3, 1.0
    humans, nxt = (torch.randn(b, N, 5, generator=g, dtype=dtype) for _ in range(2))
    mask = (torch.arange(N)[None] < torch.tensor(HUMANS)[:, None]).to(dtype)
    mask[10:14, 2] = 0.0
    target = torch.randn(b, generator=g, dtype=dtype)
    if not obstacles:
        return robot, humans, mask, target, nxt, None, None
    # edges within 1 m of the robot (the range is 3 m): every real edge is in range
    edges = robot[:, None, :2].repeat(1, E, 2) + torch.rand(b, E, 4, generator=g, dtype=dtype) - 0.5
    edge_mask = (torch.arange(E)[None] < torch.tensor(EDGES)[:, None]).to(dtype)
    return robot, humans, mask, target, nxt, edges, edge_mask


def _padded_and_bucketed(pair: str, obstacles: bool, dtype: torch.dtype, cost: BucketCost = EVERY_SHAPE):
    value, motion = _nets(pair, obstacles, dtype)
    f = FusedGraphs(value, motion)
    robot, humans, mask, target, nxt, edges, edge_mask = _minibatch(obstacles, dtype)
    nodes = f.obstacle_nodes(robot, edges, edge_mask)
    nxt = None if motion is None else nxt
    padded_losses = f.loss_and_grad(robot, humans, mask, target, nxt, 0.5, nodes)
    padded = [q.grad.clone() for q in f.optimizer_params()]
    edges_used = torch.zeros(len(HUMANS), dtype=torch.long) if nodes is None else slots_in_use(nodes[1])
    edge_slots = 0 if nodes is None else nodes[1].shape[1]
    plan = plan_buckets(slots_in_use(mask), edges_used, N, edge_slots, OBSTACLE_SLOT_STEP, cost)
    bucketed_losses = bucketed_loss_and_grad(f.loss_and_grad, f.optimizer_params(), plan, robot, humans, mask,
                                             target, nxt, 0.5, nodes)
    bucketed = [q.grad for q in f.optimizer_params()]
    return plan, padded_losses, padded, bucketed_losses, bucketed


@pytest.mark.parametrize("dtype, rtol", [(torch.float64, 1e-10), (torch.float32, 1e-5)])
@pytest.mark.parametrize("obstacles", [False, True])
@pytest.mark.parametrize("pair", list(PAIRS))
def test_bucketed_losses_and_gradients_equal_the_padded_minibatch(pair, obstacles, dtype, rtol):
    plan, padded_losses, padded, bucketed_losses, bucketed = _padded_and_bucketed(pair, obstacles, dtype)
    shapes = {(bk.humans, bk.edges): bk.stop - bk.start for bk in plan.buckets}
    assert shapes[(1, 0)] == 3 and shapes[(15, 0)] == 1  # an all-empty-world bucket (one masked slot), a bucket of one
    assert len(plan.buckets) == (7 if obstacles else 4)  # edges 3, 9, 20 -> 8, 16, 24 slots
    for got, want in zip(bucketed_losses, padded_losses):
        torch.testing.assert_close(got, want, rtol=rtol, atol=0.0)
    assert len(bucketed) == len(padded)
    for got, want in zip(bucketed, padded):
        assert got.shape == want.shape and got.dtype == want.dtype
        scale = float(want.abs().max())  # relative to the gradient's size (single entries may be ~0)
        torch.testing.assert_close(got, want, rtol=0.0, atol=rtol * max(scale, 1e-30))


@pytest.mark.parametrize("pair", list(PAIRS))
def test_a_minibatch_without_human_slots_gives_zero_slot_buckets_with_the_update_of_one_masked_slot(pair):
    """A memory of 0 human slots (the only way a bucket gets 0: MIN_HUMAN_SLOTS keeps one masked slot
    otherwise): its minibatch's buckets of 0 human slots (split by edge counts, one without obstacle nodes)
    give the losses and gradients of the padded update of the same states with one masked slot (float64,
    to 1e-10 relative: the same sums, in another order)."""
    value, motion = _nets(pair, True, torch.float64)
    f = FusedGraphs(value, motion)
    robot, humans, _, target, nxt, edges, edge_mask = _minibatch(True, torch.float64)
    humans, mask = humans[:, :1], torch.zeros(len(HUMANS), 1, dtype=torch.float64)  # one masked slot
    nxt = None if motion is None else nxt[:, :1]
    nodes = f.obstacle_nodes(robot, edges, edge_mask)
    one_slot_losses = f.loss_and_grad(robot, humans, mask, target, nxt, 0.5, nodes)
    one_slot = [q.grad.clone() for q in f.optimizer_params()]
    plan = plan_buckets(slots_in_use(mask[:, :0]), slots_in_use(nodes[1]), 0, nodes[1].shape[1], OBSTACLE_SLOT_STEP,
                        EVERY_SHAPE)
    assert [(bk.humans, bk.edges) for bk in plan.buckets] == [(0, 0), (0, 8), (0, 16), (0, 24)]
    zero_slot_losses = bucketed_loss_and_grad(f.loss_and_grad, f.optimizer_params(), plan, robot, humans[:, :0],
                                              mask[:, :0], target, None if nxt is None else nxt[:, :0], 0.5, nodes)
    for got, want in zip(zero_slot_losses, one_slot_losses):
        torch.testing.assert_close(got, want, rtol=1e-10, atol=0.0)
    for got, want in zip([q.grad for q in f.optimizer_params()], one_slot):
        assert got.shape == want.shape
        torch.testing.assert_close(got, want, rtol=0.0, atol=1e-10 * max(float(want.abs().max()), 1e-30))


def _plan_cost(plan, cost: BucketCost) -> float:
    return sum(cost.of(bk.stop - bk.start, bk.humans, bk.edges) for bk in plan.buckets)


def test_the_default_cost_joins_a_generalist_minibatch_into_a_few_buckets_cheaper_than_padding():
    """100 states as the generalist's mix gives them (4 % empty world, 57 % 5 humans of which half have
    1 to 26 edges in range, 25 % 10 humans, 14 % 15 humans): fewer buckets than shapes, more than one,
    and the chosen split costs no more than the padded minibatch or one bucket per shape."""
    g = torch.Generator().manual_seed(2)
    humans = torch.tensor([0] * 4 + [5] * 57 + [10] * 25 + [15] * 14)
    edges = torch.zeros(100, dtype=torch.long)
    edges[4:32] = torch.randint(1, 27, (28,), generator=g)
    cost = BucketCost()
    plan = plan_buckets(humans, edges, 15, 32, 8, cost)
    every = plan_buckets(humans, edges, 15, 32, 8, EVERY_SHAPE)
    assert 1 < len(plan.buckets) < len(every.buckets)
    assert _plan_cost(plan, cost) <= min(_plan_cost(every, cost), cost.of(100, 15, 32))
    assert sorted(plan.order.tolist()) == list(range(100))
    for bk in plan.buckets:  # every row of a bucket fits its slots
        rows = plan.order[bk.start : bk.stop]
        assert int(humans[rows].max()) <= bk.humans and int(edges[rows].max()) <= bk.edges


def test_slots_in_use_is_one_past_the_last_real_slot():
    real = torch.tensor([[1, 1, 0, 0], [0, 0, 0, 0], [1, 0, 1, 0], [1, 1, 1, 1]], dtype=torch.float32)
    assert slots_in_use(real).tolist() == [2, 0, 3, 4]
    assert slots_in_use(real > 0.5).tolist() == [2, 0, 3, 4]
    assert slots_in_use(torch.zeros(3, 0)).tolist() == [0, 0, 0]


def test_plan_buckets_orders_rows_by_bucket_and_rounds_slots_up():
    humans = torch.tensor([10, 3, 0, 5, 15, 3])
    edges = torch.tensor([0, 9, 0, 0, 0, 1])
    plan = plan_buckets(humans, edges, 15, 16, 8, EVERY_SHAPE)
    assert [(b.humans, b.edges, b.stop - b.start) for b in plan.buckets] == [
        (1, 0, 1), (5, 0, 1), (5, 8, 1), (5, 16, 1), (10, 0, 1), (15, 0, 1)]
    assert plan.order.tolist() == [2, 3, 5, 1, 0, 4]
    one = plan_buckets(torch.full((4,), 5), torch.zeros(4, dtype=torch.long), 5, 0, 8)
    assert [(b.start, b.stop, b.humans, b.edges) for b in one.buckets] == [(0, 4, 5, 0)]


def test_a_bad_bucket_cost_names_the_value():
    with pytest.raises(ValueError, match="BucketCost.call must be a number >= 0, got -1"):
        BucketCost(call=-1)
    with pytest.raises(ValueError, match="BucketCost.per_edge must be a number >= 0, got nan"):
        BucketCost(per_edge=float("nan"))


def test_bucket_update_must_be_a_bool():
    with pytest.raises(TrainConfigError, match="bucket_update must be True or False, got 1"):
        TrainConfig(bucket_update=1)


def _tiny_mix(method: str, **kw) -> TrainConfig:
    """A tiny mix: an empty world, 5 humans, 10 humans and the world with obstacles, obstacle nodes on."""
    worlds = ((1, {"human_num": 0}), (1, {"human_num": 5}), (1, {"human_num": 10}),
              (1, {"env_id": "CrowdObstacles-v0"}))
    return TrainConfig(method=method, seed=3, il_episodes=8, il_epochs=0, rl_episodes=0, batch_size=40,
                       val_episodes=0, num_envs=2, worlds=worlds, obstacle_nodes=True, **kw)


@pytest.mark.parametrize("method", ["rgl-linear", "mp-rgl-rc"])
def test_seeded_training_on_a_mix_bucketed_gives_the_padded_losses_and_weights(method):
    a = Trainer(_tiny_mix(method), None, progress=False).learn()
    b = Trainer(_tiny_mix(method, bucket_update=False), None, progress=False).learn()
    a.updater.bucket_cost = EVERY_SHAPE  # many buckets (the default cost keeps one for these 40 states)
    idx = torch.randint(0, len(a.memory), (8, 40), generator=torch.Generator().manual_seed(0))
    plan = a.updater._bucket_plan(a.memory.mask[idx[0]], a.updater.fused.obstacle_nodes(
        a.memory.robot[idx[0]], *a.memory.obstacles_of(idx[0])))
    assert plan is not None and len(plan.buckets) > 1  # the mix's minibatches are bucketed
    la, ma = a._train_on(idx, lambda i: a.memory.mc_value[i])
    lb, mb = b._train_on(idx, lambda i: b.memory.mc_value[i])
    torch.testing.assert_close(torch.stack(la), torch.stack(lb), rtol=1e-5, atol=1e-7)
    torch.testing.assert_close(torch.stack(ma), torch.stack(mb), rtol=1e-5, atol=1e-7)
    for (k, x), y in zip(a.policy.state_dict().items(), b.policy.state_dict().values()):
        # Adam divides by sqrt(v): a gradient entry near 0 moves its weight by ~lr whatever its rounding,
        # so weights are compared as in test_compiled_update (the losses above are the tight check)
        torch.testing.assert_close(x, y, rtol=1e-4, atol=1e-5, msg=k)
    # the optimiser state keeps its layout (a run from before resumes with it)
    sa, sb = a.optimizer.state_dict(), b.optimizer.state_dict()
    assert sa["param_groups"] == sb["param_groups"] and sa["state"].keys() == sb["state"].keys()


def test_a_minibatch_of_one_shape_runs_the_padded_update():
    """Every state with all its human slots real and no obstacle nodes (a single world): no plan."""
    tr = Trainer(TrainConfig(method="mp-rgl-rc", seed=3, il_episodes=2, il_epochs=0, rl_episodes=0,
                             val_episodes=0, num_envs=2), None, progress=False)
    assert tr.updater._bucketed
    assert tr.updater._bucket_plan(torch.ones(7, 5), None) is None


def _shapes_of(tr: Trainer, idx: torch.Tensor) -> set[tuple[int, int]]:
    """The (humans, edges) shapes of the buckets of minibatches idx (U, B) that a compiled update compiles."""
    m, up, out = tr.memory, tr.updater, set()
    for i in idx:
        plan = up._bucket_plan(m.mask[i], up.fused.obstacle_nodes(m.robot[i], *m.obstacles_of(i)))
        out |= {(bk.humans, bk.edges) for bk in plan.buckets if bk.stop - bk.start > 1}
    return out


@pytest.mark.slow
def test_compiled_bucketed_update_steps_as_the_eager_one_and_new_bucket_sizes_compile_nothing():
    """compile_update with buckets on a tiny mix: the eager bucketed losses to float32 rounding; after
    a first pass, minibatches whose buckets have other sizes but known shapes add no compiled graph
    (the batch dim is dynamic), and the compiled shapes stay within MAX_COMPILED_BUCKET_SHAPES."""
    from torch._dynamo.utils import counters

    from rgl_agent.training.updates import MAX_COMPILED_BUCKET_SHAPES

    cfg = _tiny_mix("rgl-linear")
    a = Trainer(cfg.replace(compile_update=True), None, progress=False).learn()
    b = Trainer(cfg, None, progress=False).learn()
    a.updater.bucket_cost = b.updater.bucket_cost = EVERY_SHAPE
    first = torch.randint(0, len(a.memory), (6, 40), generator=torch.Generator().manual_seed(0))
    la, _ = a._train_on(first, lambda i: a.memory.mc_value[i])
    lb, _ = b._train_on(first, lambda i: b.memory.mc_value[i])
    torch.testing.assert_close(torch.stack(la), torch.stack(lb), rtol=1e-5, atol=1e-7)
    assert a.updater._compiled is not None and 0 < len(a.updater._compiled.bucket_shapes) <= MAX_COMPILED_BUCKET_SHAPES
    later = torch.randint(0, len(a.memory), (12, 40), generator=torch.Generator().manual_seed(1))
    known = [i for i in later if _shapes_of(a, i[None]) <= a.updater._compiled.bucket_shapes]
    assert len(known) >= 4  # minibatches of new bucket sizes, known shapes
    graphs = counters["stats"]["unique_graphs"]
    a._train_on(torch.stack(known), lambda i: a.memory.mc_value[i])
    assert counters["stats"]["unique_graphs"] == graphs
