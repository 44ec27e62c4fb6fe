"""The hand-written update with obstacle nodes (:class:`rgl_agent.training.fused.FusedGraphs` with the
value graph's f_o and obstacle blocks): gradients equal autograd's in float64, padded and far edges
contribute nothing, Adam steps equal the eager (autograd) update's, and a seeded run is deterministic."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from crowdnav_env import ENV_IDS, CrowdNavConfig
from crowdnav_env.gym_env import CrowdNavEnv
from rgl_agent.nets import (
    MotionNetwork,
    MPRGLValueNetwork,
    RGLLinearValueNetwork,
    RobotCentricMotionNetwork,
)
from rgl_agent.policies import make_policy
from rgl_agent.training import ReplayMemory, TrainConfig, Trainer
from rgl_agent.training.fused import FusedGraphs, can_fuse
from rgl_agent.training.updates import Updater

OBSTACLE_WORLD = CrowdNavConfig.from_kwargs(**ENV_IDS["CrowdObstacles-v0"], time_limit=8.0)
#: (value network, motion network) of each value/motion frame pair: RGL-Linear alone, MP-RGL in the
#: world frame, MP-RGL robot-centric (mp-rgl-rc), MP-RGL with the robot-centric f_V beside the world f_P
PAIRS = {
    "rgl-linear": (RGLLinearValueNetwork, None),
    "mp-rgl-world": (MPRGLValueNetwork, MotionNetwork),
    "mp-rgl-rc": (RGLLinearValueNetwork, RobotCentricMotionNetwork),
    "mp-rgl-value-robot-centric": (RGLLinearValueNetwork, MotionNetwork),
}
B, N, E = 10, 4, 6  # states, human slots, edge slots


def _nets(pair: str, obstacle_nodes: bool = True, dtype=torch.float64):
    value_cls, motion_cls = PAIRS[pair]
    torch.manual_seed(4)
    value = value_cls(obstacle_nodes=obstacle_nodes).to(dtype)
    motion = None if motion_cls is None else motion_cls().to(dtype)
    return value, motion


def _batch(dtype=torch.float64):
    """B states near the origin with N humans (some padded) and E edges: states 0-5 have edges in
    range (state 1 only some: the rest padded, state 2 one beyond the 3 m range), states 6 and 7 none
    in range (all padding / all far), state 8 no humans."""
    g = torch.Generator().manual_seed(7)
    robot = torch.randn(B, 9, generator=g, dtype=dtype)
    robot[:, 4], robot[:, 7] = 0.3, 1.0
    humans, nxt = torch.randn(B, N, 5, generator=g, dtype=dtype), torch.randn(B, N, 5, generator=g, dtype=dtype)
    mask = torch.ones(B, N, dtype=dtype)
    mask[3, 2:] = 0.0
    mask[8] = 0.0
    edges = torch.rand(B, E, 4, generator=g, dtype=dtype) * 4.0 - 2.0
    edge_mask = torch.ones(B, E, dtype=dtype)
    edge_mask[1, 3:] = 0.0
    edges[2, 0] += 40.0
    edge_mask[6] = 0.0
    edges[7] += 50.0
    return robot, humans, mask, torch.randn(B, generator=g, dtype=dtype), nxt, edges, edge_mask


def _autograd(f: FusedGraphs, robot, humans, mask, target, nxt, edges, edge_mask, weight=0.5):
    """Losses and the gradient of every optimised parameter by autograd through ``f``'s forward."""
    v, pred = f(robot, humans, mask, edges, edge_mask)
    loss_v = torch.nn.functional.mse_loss(v, target)
    loss_m = torch.zeros((), dtype=v.dtype)
    if pred is not None:
        w = mask[..., None]
        loss_m = (((pred - nxt) ** 2) * w).sum() / (w.sum() * pred.shape[-1]).clamp(min=1.0)
    params = f.optimizer_params()
    for q in params:
        q.grad = None
    (loss_v + weight * loss_m).backward()
    grads = [q.grad.clone() for q in params]
    for q in params:
        q.grad = None
    return (loss_v.detach(), loss_m.detach()), grads


@pytest.mark.parametrize("pair", list(PAIRS))
def test_hand_written_gradients_with_obstacle_nodes_equal_autograd_in_float64(pair):
    value, motion = _nets(pair)
    assert can_fuse(value, motion)
    f = FusedGraphs(value, motion)
    robot, humans, mask, target, nxt, edges, edge_mask = _batch()
    # the stacked forward is the networks' own function
    v, pred = f(robot, humans, mask, edges, edge_mask)
    torch.testing.assert_close(v, value(robot[:, None], humans, mask, edges, edge_mask)[:, 0], rtol=1e-12, atol=1e-12)
    if motion is not None:
        torch.testing.assert_close(pred, motion(robot, humans, mask)[0], rtol=1e-12, atol=1e-12)
    # (mp-rgl-rc: autograd's motion loss is the world-frame one, equal to the robot-centric one the
    # hand-written update computes: a rigid change of frame keeps squared errors)
    want_l, want = _autograd(f, robot, humans, mask, target, nxt, edges, edge_mask)
    got_l = f.loss_and_grad(robot, humans, mask, target, nxt, 0.5, f.obstacle_nodes(robot, edges, edge_mask))
    got = [q.grad for q in f.optimizer_params()]
    torch.testing.assert_close(got_l[0], want_l[0], rtol=1e-12, atol=1e-14)
    torch.testing.assert_close(got_l[1], want_l[1], rtol=1e-12, atol=1e-14)
    assert {id(q) for q in value.graph.f_o.parameters()} <= {id(q) for q in f.optimizer_params()}  # f_o is optimised
    assert len(got) == len(want)
    for q, g_want, g_got in zip(f.optimizer_params(), want, got):
        assert g_got is not None and g_got.shape == q.shape
        torch.testing.assert_close(g_got, g_want, rtol=1e-10, atol=1e-13)
    assert float(value.graph.f_o[0].weight.grad.abs().sum()) > 0.0


def test_robot_centric_motion_loss_gradients_with_obstacle_nodes_equal_autograd_in_float64():
    """mp-rgl-rc: every gradient, motion graph included, equals autograd through the eager networks."""
    value, motion = _nets("mp-rgl-rc")
    reference_value, reference_motion = copy.deepcopy(value), copy.deepcopy(motion)
    f = FusedGraphs(value, motion)
    robot, humans, mask, target, nxt, edges, edge_mask = _batch()
    nodes = f.obstacle_nodes(robot, edges, edge_mask)
    loss_v, loss_m = f.loss_and_grad(robot, humans, mask, target, nxt, 0.5, nodes)
    v = reference_value(robot[:, None], humans, mask, edges, edge_mask)[:, 0]
    pred, true_next = reference_motion.prediction_and_target(robot, humans, mask, nxt)
    w = mask[..., None]
    want_m = (((pred - true_next) ** 2) * w).sum() / (w.sum() * pred.shape[-1]).clamp(min=1.0)
    want_v = torch.nn.functional.mse_loss(v, target)
    (want_v + 0.5 * want_m).backward()
    torch.testing.assert_close(loss_v, want_v.detach(), rtol=1e-12, atol=1e-14)
    torch.testing.assert_close(loss_m, want_m.detach(), rtol=1e-12, atol=1e-14)
    # both graphs have one shape here, so the fused parameters are stacked (graph 0 f_V, graph 1 f_P)
    for kind, i in f._layout:
        assert kind == "stacked"
    hand = dict(zip(_graph_param_names(), f.stacked))
    for name, stacked in hand.items():
        for k, net in enumerate((reference_value, reference_motion)):
            torch.testing.assert_close(stacked.grad[k], net.graph.get_parameter(name).grad, rtol=1e-10, atol=1e-13)
    for mine, ref in ((value.head, reference_value.head), (motion.head, reference_motion.head),
                      (value.graph.f_o, reference_value.graph.f_o)):
        for p, q in zip(mine.parameters(), ref.parameters()):
            torch.testing.assert_close(p.grad, q.grad, rtol=1e-10, atol=1e-13)


def _graph_param_names() -> list[str]:
    """The names of a relational graph's parameters in the order of ``fused._graph_params``."""
    return ["f_r.0.weight", "f_r.0.bias", "f_r.2.weight", "f_r.2.bias", "f_h.0.weight", "f_h.0.bias",
            "f_h.2.weight", "f_h.2.bias", "w_a", "w.0", "w.1"]


@pytest.mark.parametrize("pair", ["rgl-linear", "mp-rgl-world"])
def test_padded_or_far_edges_give_the_update_of_the_network_without_obstacle_nodes(pair):
    """A minibatch whose edges are all padding or all beyond the sensing range: the losses and every
    gradient equal those of the same network without obstacle nodes (float64: the losses bit for bit, the
    gradients to rounding, as the longer sums of zeros may be ordered differently), and f_o's are exactly 0."""
    value, motion = _nets(pair)
    plain_value, plain_motion = _nets(pair, obstacle_nodes=False)
    plain_value.load_state_dict({k: v for k, v in value.state_dict().items() if ".f_o." not in k})
    if motion is not None:
        plain_motion.load_state_dict(motion.state_dict())
    f, plain = FusedGraphs(value, motion), FusedGraphs(plain_value, plain_motion)
    robot, humans, mask, target, nxt, edges, edge_mask = _batch()
    for e, em in ((edges, torch.zeros_like(edge_mask)), (edges + 50.0, edge_mask)):
        got_l = f.loss_and_grad(robot, humans, mask, target, nxt, 0.5, f.obstacle_nodes(robot, e, em))
        want_l = plain.loss_and_grad(robot, humans, mask, target, nxt, 0.5)
        assert torch.equal(got_l[0], want_l[0]) and torch.equal(got_l[1], want_l[1])
        fo = {id(q) for q in value.graph.f_o.parameters()}
        got = [q.grad for q in f.optimizer_params() if id(q) not in fo]
        want = [q.grad for q in plain.optimizer_params()]
        assert len(got) == len(want)
        for g_got, g_want in zip(got, want):
            torch.testing.assert_close(g_got, g_want, rtol=1e-12, atol=1e-15)
        for q in value.graph.f_o.parameters():
            assert not q.grad.any()


def _obstacle_rows(n_states: int = 8) -> dict[str, torch.Tensor]:
    """Observations of CrowdObstacles-v0 resets; the first three states without obstacles."""
    env = CrowdNavEnv(**{k: v for k, v in OBSTACLE_WORLD.to_dict().items() if k != "robot_num"})
    obs = [env.reset(seed=s)[0] for s in range(n_states)]
    rows = {k: torch.as_tensor(np.stack([o[k] for o in obs])) for k in obs[0]}
    rows["obstacle_mask"][:3] = 0.0
    return rows


@pytest.mark.parametrize("method", ["rgl-linear", "mp-rgl-multistep", "mp-rgl-rc"])
def test_obstacle_node_updates_step_as_the_eager_autograd_ones(method):
    """Five Adam steps of the hand-written update give the eager (autograd) update's losses and weights
    to float32 rounding (Adam takes float32 parameters only)."""
    rows = _obstacle_rows()
    env = CrowdNavEnv(**{k: v for k, v in OBSTACLE_WORLD.to_dict().items() if k != "robot_num"})
    g = torch.Generator().manual_seed(0)
    nxt = rows["humans"] + 0.1 * torch.randn(rows["humans"].shape, generator=g)
    target = torch.randn(len(nxt), generator=g)
    runs = []
    for fused in (True, False):
        policy = make_policy(method, env.observation_space, env.action_space, seed=0, obstacle_nodes=True)
        cfg = TrainConfig(method=method, env=OBSTACLE_WORLD, obstacle_nodes=True, fused_update=fused)
        updater = Updater(policy, ReplayMemory(8, rows["humans"].shape[1], rows["obstacles"].shape[1]), cfg)
        assert (updater.fused is not None) == fused
        losses = [updater.step(rows["robot"], rows["humans"], rows["mask"], target, nxt,
                               (rows["obstacles"], rows["obstacle_mask"])) for _ in range(5)]
        runs.append((policy.state_dict(), losses))
    (fused_state, fused_losses), (eager_state, eager_losses) = runs
    for (lv, lm), (ev, em) in zip(fused_losses, eager_losses):
        torch.testing.assert_close(lv, ev, rtol=1e-5, atol=1e-7)
        torch.testing.assert_close(lm, em, rtol=1e-5, atol=1e-7)
    assert any(".f_o." in k for k in fused_state)
    for k in fused_state:
        torch.testing.assert_close(fused_state[k], eager_state[k], rtol=1e-4, atol=1e-5)


def test_a_seeded_obstacle_node_run_on_the_hand_written_update_is_deterministic():
    cfg = TrainConfig(method="mp-rgl-rc", seed=2, il_episodes=2, il_epochs=1, rl_episodes=2, train_batches=3,
                      batch_size=16, val_episodes=0, target_update_interval=2, num_envs=2, epsilon_decay_episodes=2,
                      env=OBSTACLE_WORLD, obstacle_nodes=True, async_collection=False)
    a = Trainer(cfg, None, progress=False)
    assert a.fused is not None
    a.learn()
    b = Trainer(cfg, None, progress=False).learn()
    sa, sb = a.policy.state_dict(), b.policy.state_dict()
    assert sa.keys() == sb.keys() and any(".f_o." in k for k in sa)
    for k in sa:
        assert torch.equal(sa[k], sb[k]), k
