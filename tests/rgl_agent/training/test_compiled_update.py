"""compile_update: the hand-written update under torch.compile equals the eager one (float32 rounding);
one compiled function per shape (:mod:`rgl_agent.training.compiled_update`): each compiles one graph, the
bucket shapes beyond the cap run eagerly, a shape that would compile again warns and runs eagerly, and
(slow) the real update over more shapes than torch._dynamo's recompile limit never falls back."""

from __future__ import annotations

import warnings

import pytest
import torch
from gymnasium import spaces

from crowdnav_env import ENV_IDS, CrowdNavConfig
from crowdnav_env.observation import observation_space
from rgl_agent.nets import RGLLinearValueNetwork, RobotCentricMotionNetwork
from rgl_agent.policies import make_policy
from rgl_agent.training import ReplayMemory, TrainConfig, Trainer
from rgl_agent.training.buckets import BucketCost, bucketed_loss_and_grad, plan_buckets, slots_in_use
from rgl_agent.training.compiled_update import ENTRIES_PER_BUCKET_SHAPE, CompiledUpdate
from rgl_agent.training.config import TrainConfigError
from rgl_agent.training.fused import OBSTACLE_SLOT_STEP, FusedGraphs
from rgl_agent.training.updates import Updater

#: one call per distinct shape: every shape its own bucket (the default cost joins some)
EVERY_SHAPE = BucketCost(call=0.0, call_obstacles=0.0)


def _tiny(method: str, **kw) -> TrainConfig:
    return TrainConfig(method=method, seed=3, il_episodes=6, il_epochs=0, rl_episodes=0, train_batches=5,
                       batch_size=20, val_episodes=0, num_envs=2, **kw)


def test_compile_update_needs_the_hand_written_update():
    with pytest.raises(TrainConfigError, match="needs fused_update=True"):
        _tiny("mp-rgl-multistep", compile_update=True, fused_update=False)
    with pytest.raises(TrainConfigError, match="compile_update must be True or False, got 1"):
        _tiny("mp-rgl-multistep", compile_update=1)


@pytest.mark.slow
@pytest.mark.parametrize("method", ["mp-rgl-multistep", "lm-sarl-linear"])
def test_compiled_update_steps_as_the_eager_one_and_other_batch_sizes_run_eagerly(method):
    """Five compiled updates give the eager losses and weights to float32 rounding; a minibatch
    of another size (IL's last) runs the eager function, so it compiles nothing new."""
    _assert_compiled_steps_as_eager(_tiny(method))


@pytest.mark.slow
def test_compiled_update_with_obstacle_nodes_steps_as_the_eager_one():
    """RGL-Linear with obstacle nodes in CrowdObstacles-v0 (the minibatch's obstacle nodes gathered
    outside the compiled function): five compiled updates give the eager losses and weights."""
    world = CrowdNavConfig.from_kwargs(**ENV_IDS["CrowdObstacles-v0"], time_limit=8.0)
    _assert_compiled_steps_as_eager(_tiny("rgl-linear", env=world, obstacle_nodes=True))


def _assert_compiled_steps_as_eager(cfg: TrainConfig) -> None:
    """Five compiled updates of ``cfg``'s trainer give the eager hand-written update's losses and
    weights to float32 rounding; a minibatch of another size runs eagerly."""
    a = Trainer(cfg.replace(compile_update=True), None, progress=False).learn()
    b = Trainer(cfg, None, progress=False).learn()
    idx = torch.randint(0, len(a.memory), (5, 20), generator=torch.Generator().manual_seed(0))
    la, ma = a._train_on(idx, lambda i: a.memory.mc_value[i])
    lb, mb = b._train_on(idx, lambda i: b.memory.mc_value[i])
    assert a.updater._compiled is not None and not a.updater._compiled.failed  # compiled, no fallback
    assert a.updater._compiled.eager_shapes == {}
    torch.testing.assert_close(torch.stack(la), torch.stack(lb), rtol=1e-5, atol=1e-7)
    torch.testing.assert_close(torch.stack(ma), torch.stack(mb), rtol=1e-5, atol=1e-7)
    sa, sb = a.policy.state_dict(), b.policy.state_dict()
    for k in sa:
        torch.testing.assert_close(sa[k], sb[k], rtol=1e-4, atol=1e-5)
    small = idx[0, :7]
    assert not a.updater._uses_compiled(a.memory.robot[small])
    torch.testing.assert_close(a.updater.update(small, a.memory.mc_value[small])[0],
                               b.updater.update(small, b.memory.mc_value[small])[0], rtol=1e-5, atol=1e-7)


def test_a_failing_compile_warns_and_the_updates_run_eagerly(monkeypatch):
    """A compile error (a stand-in torch.compile whose function raises, as inductor does without a C++
    compiler) gives one warning; that update and the later ones are the eager update's, bit for bit."""
    cfg = _tiny("mp-rgl-multistep")
    a = Trainer(cfg.replace(compile_update=True), None, progress=False).learn()
    b = Trainer(cfg, None, progress=False).learn()

    def broken(*args):
        raise RuntimeError("no C++ compiler")

    monkeypatch.setattr(torch, "compile", lambda fn, **kw: broken)
    idx = torch.randint(0, len(a.memory), (3, 20), generator=torch.Generator().manual_seed(0))
    with pytest.warns(RuntimeWarning, match="compile_update: torch.compile of the update failed .*no C\\+\\+ compiler"):
        la, _ = a._train_on(idx, lambda i: a.memory.mc_value[i])
    lb, _ = b._train_on(idx, lambda i: b.memory.mc_value[i])
    assert a.updater._compiled is not None and a.updater._compiled.failed
    assert torch.equal(torch.stack(la), torch.stack(lb))
    for (k, x), y in zip(a.policy.state_dict().items(), b.policy.state_dict().values()):
        assert torch.equal(x, y), k


@pytest.mark.slow
@pytest.mark.parametrize("method", ["mp-rgl-multistep", "lm-sarl-linear"])
def test_compiled_update_on_zero_human_slots_steps_as_the_eager_one_on_one_masked_slot(method):
    """A memory of 0 human slots compiles its update (zero-size human dims, no fallback) and three compiled
    steps give the losses and weights of the eager update on the same states with one masked slot."""
    b = 20
    g = torch.Generator().manual_seed(3)
    robot = torch.randn(b, 9, generator=g)
    robot[:, 4], robot[:, 7] = 0.3, 1.0
    humans, next_humans, target = torch.randn(b, 1, 5, generator=g), torch.randn(b, 1, 5, generator=g), torch.randn(b)
    runs = []
    for slots, compiled in ((0, True), (1, False)):
        policy = make_policy(method, observation_space(CrowdNavConfig(), slots), spaces.Discrete(81), seed=0)
        updater = Updater(policy, ReplayMemory(8, slots),
                          TrainConfig(method=method, batch_size=b, compile_update=compiled))
        losses = [torch.stack(updater.step(robot, humans[:, :slots], torch.zeros(b, slots), target,
                                           next_humans[:, :slots])) for _ in range(3)]
        assert (updater._compiled is not None and not updater._compiled.failed) == compiled  # compiled, no fallback
        runs.append((torch.stack(losses), policy.state_dict()))
    (losses0, weights0), (losses1, weights1) = runs
    torch.testing.assert_close(losses0, losses1, rtol=1e-5, atol=1e-7)
    for k in weights0:
        torch.testing.assert_close(weights0[k], weights1[k], rtol=1e-4, atol=1e-5, msg=k)


class _CountingBackend:
    """A torch.compile backend that runs the captured graph as is and counts the graphs: with
    ``fullgraph=True`` one per compiled entry."""

    def __init__(self) -> None:
        self.graphs = 0

    def __call__(self, gm: torch.fx.GraphModule, example_inputs) -> object:
        self.graphs += 1
        return gm.forward


class _Toy(torch.nn.Module):
    """A stand-in of :class:`~rgl_agent.training.fused.FusedGraphs` whose ``loss_and_grad`` (the same
    signature) reads every input and sets the gradient of its one parameter, cheap to compile."""

    def __init__(self) -> None:
        super().__init__()
        self.w = torch.nn.Parameter(torch.ones(1, dtype=torch.float64))

    def loss_and_grad(self, robot, humans, mask, target, next_humans, motion_weight, obstacle_nodes=None,
                      value_norm=None, motion_norm=None):
        v = robot.sum(1) + (humans.sum(-1) * mask).sum(1) + motion_weight * (next_humans.sum(-1) * mask).sum(1)
        if obstacle_nodes is not None:
            v = v + (obstacle_nodes[0].sum(-1) * obstacle_nodes[1]).sum(1)
        norm = float(robot.shape[0]) if value_norm is None else value_norm
        err = self.w * v - target
        self.w.grad = (2.0 * err * v).sum(0, keepdim=True) / norm
        return (err * err).sum() / norm, mask.sum() / (1.0 if motion_norm is None else motion_norm)


def _mixed_minibatch(g: torch.Generator, b: int, humans: int = 15, edges: int = 24, dtype=torch.float64,
                     real_humans: tuple[int, ...] = (0, 5, 10, 15)):
    """b states of ``real_humans`` real humans each (of ``humans`` slots) and 0 to ``edges`` real obstacle nodes
    (the value graph's, features (b, edges, 8)), as :meth:`~rgl_agent.training.fused.FusedGraphs.loss_and_grad`
    takes them; the rows are views into a larger tensor (storage offset > 0), as the trainer's minibatches."""
    robot = torch.randn(2, b, 9, generator=g, dtype=dtype)[1]
    robot[:, 4], robot[:, 7] = 0.3, 1.0
    real_h = torch.tensor(real_humans)[torch.randint(0, len(real_humans), (b,), generator=g)].clamp(max=humans)
    mask = (torch.arange(humans)[None] < real_h[:, None]).to(dtype)
    hum, nxt = (torch.randn(b, humans, 5, generator=g, dtype=dtype) for _ in range(2))
    real_e = torch.randint(0, edges + 1, (b,), generator=g) * (real_h == 5)  # edges: the 5-human world only
    real = torch.arange(edges)[None] < real_e[:, None]
    feats = torch.randn(b, edges, 8, generator=g, dtype=dtype) * real[..., None]
    return robot, hum, mask, torch.randn(b, generator=g, dtype=dtype), nxt, (feats, real)


def _bucketed(fn, params, robot, humans, mask, target, nxt, nodes, cost):
    plan = plan_buckets(slots_in_use(mask), slots_in_use(nodes[1]), mask.shape[1], nodes[1].shape[1],
                        OBSTACLE_SLOT_STEP, cost)
    return plan, bucketed_loss_and_grad(fn, params, plan, robot, humans, mask, target, nxt, 0.5, nodes)


def test_bucket_shapes_beyond_the_cap_run_eagerly_and_each_compiled_shape_compiles_once():
    """Minibatches of many bucket shapes and sizes, a compiled shape met first as its minibatch's first
    bucket (a minibatch without empty-world states) and later inside one: the first two shapes compile one
    graph each, whatever their sizes and places; the later ones run eagerly, named with the reason; every
    loss and gradient equals the eager function's."""
    backend, toy = _CountingBackend(), _Toy()
    compiled = CompiledUpdate(toy.loss_and_grad, max_bucket_shapes=2, backend=backend)
    g = torch.Generator().manual_seed(0)
    shapes = set()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for b, real_humans in ((25, (5, 10, 15)), (30, (0, 5, 10, 15)), (37, (0, 5, 10, 15)), (41, (0, 5, 10, 15))):
            robot, humans, mask, target, nxt, nodes = _mixed_minibatch(g, b, real_humans=real_humans)
            plan, got = _bucketed(compiled.bucket, [toy.w], robot, humans, mask, target, nxt, nodes, EVERY_SHAPE)
            got_grad = toy.w.grad.clone()
            _, want = _bucketed(toy.loss_and_grad, [toy.w], robot, humans, mask, target, nxt, nodes, EVERY_SHAPE)
            torch.testing.assert_close(got, want, rtol=1e-12, atol=0.0)
            torch.testing.assert_close(got_grad, toy.w.grad, rtol=1e-12, atol=0.0)
            shapes |= {(bk.humans, bk.edges) for bk in plan.buckets if bk.stop - bk.start > 1}
    assert [str(w.message) for w in caught if "compile_update" in str(w.message)] == []  # nothing compiled twice
    assert len(shapes) > 4  # far more shapes than the cap
    assert len(compiled.bucket_shapes) == 2 and backend.graphs == 2
    beyond = {k for k, why in compiled.eager_shapes.items() if why == "beyond the first 2 bucket shapes"}
    assert {(h, e) for _, h, e in beyond} == shapes - compiled.bucket_shapes


def test_a_shape_that_would_compile_again_warns_and_runs_eagerly():
    """A padded minibatch's shape is compiled for its batch size: another size of it would be a second
    entry, so it is named in a warning and runs eagerly (the same losses), and nothing compiles again."""
    backend, toy = _CountingBackend(), _Toy()
    compiled = CompiledUpdate(toy.loss_and_grad, backend=backend)
    g = torch.Generator().manual_seed(1)
    first = _mixed_minibatch(g, 20)
    torch.testing.assert_close(compiled.padded(*first[:5], 0.5, first[5]), toy.loss_and_grad(*first[:5], 0.5, first[5]))
    other = _mixed_minibatch(g, 21)
    with pytest.warns(RuntimeWarning, match="compile_update: the padded shape of 15 human and 24 obstacle-node slots "
                                            "would compile past its 1 entry; it runs eagerly from here on"):
        got = compiled.padded(*other[:5], 0.5, other[5])
    torch.testing.assert_close(got, toy.loss_and_grad(*other[:5], 0.5, other[5]))
    assert backend.graphs == 1 and ("padded", 15, 24) in compiled.eager_shapes
    compiled.padded(*other[:5], 0.5, other[5])  # eager from now on: no second warning, no compile
    assert backend.graphs == 1


class _ThresholdToy(_Toy):
    """:class:`_Toy` with a branch on the batch size at every multiple of 10: dynamo guards each compiled entry
    on its interval, as inductor's code generation guards a bucket's dynamic batch size at element-count
    thresholds (``75*B <= 4096``)."""

    def loss_and_grad(self, robot, *args, **kwargs):
        out = super().loss_and_grad(robot, *args, **kwargs)
        for k in range(1, 10):
            if robot.shape[0] > 10 * k:
                out = (out[0] + 0.0, out[1])
        return out


def test_a_bucket_shape_split_by_batch_size_guards_gets_its_entries_then_warns():
    """A bucket shape whose compiled entries are guarded on intervals of the batch size compiles one entry
    per interval up to ENTRIES_PER_BUCKET_SHAPE, silently; the next interval is named in a warning and runs
    eagerly (the same losses), and nothing compiles after it."""
    backend, toy = _CountingBackend(), _ThresholdToy()
    compiled = CompiledUpdate(toy.loss_and_grad, backend=backend)
    g = torch.Generator().manual_seed(2)
    sizes = [5 + 10 * i for i in range(ENTRIES_PER_BUCKET_SHAPE)]  # one in each interval
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for b in sizes:
            robot, humans, mask, target, nxt, _ = _mixed_minibatch(g, b, real_humans=(5,))
            got = compiled.bucket(robot, humans, mask, target, nxt, 0.5, None)
            torch.testing.assert_close(got, toy.loss_and_grad(robot, humans, mask, target, nxt, 0.5, None))
    assert [str(w.message) for w in caught if "compile_update" in str(w.message)] == []
    assert backend.graphs == ENTRIES_PER_BUCKET_SHAPE and compiled.eager_shapes == {}
    robot, humans, mask, target, nxt, _ = _mixed_minibatch(g, 10 * ENTRIES_PER_BUCKET_SHAPE + 5, real_humans=(5,))
    with pytest.warns(RuntimeWarning, match="compile_update: the bucket shape of 15 human and 0 obstacle-node slots "
                                            f"would compile past its {ENTRIES_PER_BUCKET_SHAPE} entries"):
        got = compiled.bucket(robot, humans, mask, target, nxt, 0.5, None)
    torch.testing.assert_close(got, toy.loss_and_grad(robot, humans, mask, target, nxt, 0.5, None))
    assert backend.graphs == ENTRIES_PER_BUCKET_SHAPE and ("bucket", 15, 0) in compiled.eager_shapes


def test_a_bad_bucket_shape_cap_names_the_value():
    with pytest.raises(ValueError, match="CompiledUpdate: max_bucket_shapes must be an int >= 0, got -1"):
        CompiledUpdate(_Toy().loss_and_grad, max_bucket_shapes=-1)
    with pytest.raises(ValueError, match="CompiledUpdate: backend must be a torch.compile backend .*got 3"):
        CompiledUpdate(_Toy().loss_and_grad, backend=3)


@pytest.mark.slow
def test_more_compiled_shapes_than_dynamos_recompile_limit_compile_once_each_and_never_fall_back():
    """mp-rgl-rc's hand-written update with obstacle nodes (float64, the graph captured by a counting
    backend: dynamo's guards, no inductor): minibatches of far more bucket shapes than the cap, bucketed,
    and padded minibatches of three obstacle-node slot counts compile one graph per shape, more than
    torch._dynamo's recompile limit (8) together, with no warning (no shape compiled twice or fell back);
    the losses and gradients are the eager function's."""
    torch.manual_seed(5)
    f = FusedGraphs(RGLLinearValueNetwork(obstacle_nodes=True).double(), RobotCentricMotionNetwork().double())
    params = f.optimizer_params()
    backend = _CountingBackend()
    compiled = CompiledUpdate(f.loss_and_grad, backend=backend)
    assert compiled.max_bucket_shapes + 3 > torch._dynamo.config.recompile_limit
    g = torch.Generator().manual_seed(2)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for b, edges in ((40, 24), (33, 24), (40, 16), (45, 24), (40, 8)):
            robot, humans, mask, target, nxt, nodes = _mixed_minibatch(g, b, edges=edges)
            batch = (robot, humans, mask, target, nxt, nodes, EVERY_SHAPE)
            _, want = _bucketed(f.loss_and_grad, params, *batch)
            want_grads = [p.grad.clone() for p in params]
            _, got = _bucketed(compiled.bucket, params, *batch)
            torch.testing.assert_close(got, want, rtol=1e-10, atol=0.0)
            for p, exp in zip(params, want_grads):
                torch.testing.assert_close(p.grad, exp, rtol=1e-10, atol=1e-12)
            if b == 40:  # a padded minibatch of this edge count
                torch.testing.assert_close(compiled.padded(robot, humans, mask, target, nxt, 0.5, nodes),
                                           f.loss_and_grad(robot, humans, mask, target, nxt, 0.5, nodes))
    assert [str(w.message) for w in caught if "compile_update" in str(w.message)] == []
    assert len(compiled.bucket_shapes) == compiled.max_bucket_shapes and compiled.eager_shapes
    assert all(why.startswith("beyond the first") for why in compiled.eager_shapes.values())
    padded = [k for k in compiled.compiled_shapes if k[0] == "padded"]
    assert len(padded) == 3 and backend.graphs == len(compiled.compiled_shapes) > torch._dynamo.config.recompile_limit
