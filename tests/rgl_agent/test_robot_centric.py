"""The robot-centric MP-RGL (``mp-rgl-rc``, ``motion_frame="robot-centric"``): frame transforms
against hand-computed values, invariance of the decision to moving and rotating the whole scene
(with the world-frame MP-RGL as the counter-example), save/load, the lean planner path against
the reference, the training settings and a tiny training run."""

from __future__ import annotations

import json
import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from safetensors import safe_open
from safetensors.torch import save as save_bytes

import crowdnav_env  # noqa: F401  (registers CrowdCircle-v0)
import rgl_agent
from rgl_agent import load_policy, make_policy
from rgl_agent.features import humans_from_robot_frame, humans_to_robot_frame
from rgl_agent.nets import MotionNetwork, RGLLinearValueNetwork, RobotCentricMotionNetwork
from rgl_agent.policies import MPRGLMultistepPolicy, MPRGLPolicy, MPRGLRobotCentricPolicy
from rgl_agent.training import TrainConfig, Trainer
from rgl_agent.training.config import TrainConfigError

N_HEADINGS = 16  # the holonomic action table: stop, then 16 headings x 5 speeds, heading-major


@pytest.fixture(scope="module")
def env():
    e = gym.make("CrowdCircle-v0")
    yield e
    e.close()


@pytest.fixture(scope="module")
def states(env) -> dict[str, np.ndarray]:
    """Observations along two seeded episodes (fixed action: heading 4 (pi/2), speed index 2)."""
    obs_list = []
    for seed in (0, 1):
        obs, _ = env.reset(seed=seed)
        for _ in range(6):
            obs_list.append(obs)
            obs, _, term, trunc, _ = env.step(1 + 4 * 5 + 2)
            if term or trunc:
                break
    return {k: np.stack([o[k] for o in obs_list]) for k in ("robot", "humans", "mask")}


def transform_scene(batch: dict[str, np.ndarray], angle: float, centre: tuple[float, float],
                    offset: tuple[float, float]) -> dict[str, np.ndarray]:
    """Rotate every position of the scene by ``angle`` (rad) about ``centre``, then shift it by
    ``offset`` (m); velocities rotate, headings turn by ``angle``, radii and v_pref stay."""
    c, s = math.cos(angle), math.sin(angle)
    rot = np.array([[c, -s], [s, c]])
    centre_, offset_ = np.asarray(centre), np.asarray(offset)

    def points(p):
        return (p - centre_) @ rot.T + centre_ + offset_

    robot = batch["robot"].astype(np.float64).copy()
    humans = batch["humans"].astype(np.float64).copy()
    robot[:, 0:2] = points(robot[:, 0:2])
    robot[:, 2:4] = robot[:, 2:4] @ rot.T
    robot[:, 5:7] = points(robot[:, 5:7])
    robot[:, 8] = robot[:, 8] + angle
    humans[..., 0:2] = points(humans[..., 0:2])
    humans[..., 2:4] = humans[..., 2:4] @ rot.T
    return {"robot": robot.astype(np.float32), "humans": humans.astype(np.float32), "mask": batch["mask"].copy()}


def rotated_action(index: torch.Tensor, k: int) -> torch.Tensor:
    """The holonomic action index whose velocity is that of ``index`` rotated by k * 2 pi / 16."""
    i = index - 1
    heading, speed = torch.div(i, 5, rounding_mode="floor"), i % 5
    return torch.where(index == 0, index, 1 + ((heading + k) % N_HEADINGS) * 5 + speed)


def action_permutation(k: int) -> torch.Tensor:
    """perm[j] = the index of action j after rotating the scene by k * 2 pi / 16."""
    return rotated_action(torch.arange(81), k)


# --------------------------------------------------------------------------- frame transforms
def test_robot_frame_transform_matches_hand_computed_values_and_inverts():
    # robot at (1, 1), goal at (1, 3): the frame's x axis is world +y, its y axis world -x
    robot = torch.tensor([[1.0, 1.0, 0.0, 0.0, 0.3, 1.0, 3.0, 1.0, 0.0]])
    humans = torch.tensor([[[1.0, 2.0, 1.0, 0.0, 0.3], [0.0, 1.0, 0.0, 2.0, 0.4]]])
    want = torch.tensor([[[1.0, 0.0, 0.0, -1.0, 0.3], [0.0, 1.0, 2.0, 0.0, 0.4]]])
    got = humans_to_robot_frame(robot, humans)
    torch.testing.assert_close(got, want, rtol=0, atol=1e-6)
    torch.testing.assert_close(humans_from_robot_frame(robot, got), humans, rtol=0, atol=1e-6)
    g = torch.Generator().manual_seed(0)
    r, h = torch.randn(7, 9, generator=g) * 4, torch.randn(7, 3, 5, generator=g) * 4
    torch.testing.assert_close(humans_from_robot_frame(r, humans_to_robot_frame(r, h)), h, rtol=0, atol=1e-5)


def test_robot_centric_motion_prediction_moves_with_the_scene_for_any_rotation(states):
    """f_P(T s) = T f_P(s) for a rigid motion T of the whole scene (any angle), while the world-frame
    f_P's prediction does not follow the scene."""
    torch.manual_seed(0)
    rc, world = RobotCentricMotionNetwork(), MotionNetwork()
    moved = transform_scene(states, 0.7, (2.0, -1.0), (5.0, 3.0))
    base = [torch.as_tensor(states[k]) for k in ("robot", "humans", "mask")]
    shifted = [torch.as_tensor(moved[k]) for k in ("robot", "humans", "mask")]

    def move_prediction(pred):
        out = transform_scene({"robot": states["robot"], "humans": pred.detach().numpy(), "mask": states["mask"]},
                              0.7, (2.0, -1.0), (5.0, 3.0))
        return torch.as_tensor(out["humans"])

    with torch.no_grad():
        torch.testing.assert_close(rc(*shifted)[0], move_prediction(rc(*base)[0]), rtol=0, atol=1e-4)
        torch.testing.assert_close(rc(*shifted)[1], rc(*base)[1], rtol=0, atol=1e-5)  # the relation matrix
        world_gap = (world(*shifted)[0] - move_prediction(world(*base)[0])).abs().max()
    assert world_gap > 0.05


# --------------------------------------------------------------------------- invariance of the decision
@pytest.mark.parametrize("k, centre, offset", [(0, (0.0, 0.0), (7.5, -3.0)), (4, (1.0, 2.0), (0.0, 0.0)),
                                               (3, (-2.0, 5.0), (-10.0, 4.0)), (11, (0.3, -0.4), (2.0, 2.0))])
def test_mp_rgl_rc_decision_is_invariant_to_shifting_and_rotating_the_scene(env, states, k, centre, offset):
    """Shift by an offset and rotate by k * 2 pi / 16 (the holonomic action set maps onto itself) about
    a point: the same action (rotated with the scene) and the same values within 1e-5 for mp-rgl-rc
    with random weights; the world-frame MP-RGL-Multistep's values change."""
    moved = transform_scene(states, k * 2.0 * math.pi / N_HEADINGS, centre, offset)
    perm = action_permutation(k)
    rc = make_policy("mp-rgl-rc", env.observation_space, env.action_space, seed=5)
    a, b = rc.plan(states), rc.plan(moved)
    assert torch.equal(b.action, rotated_action(a.action, k))
    assert torch.equal(b.plan_actions, rotated_action(a.plan_actions, k))
    # b.action_values[:, perm][:, j]: the value, in the moved scene, of action j rotated with it
    torch.testing.assert_close(b.action_values[:, perm], a.action_values, rtol=0, atol=1e-5)
    planned = b.planned_values[:, perm]
    torch.testing.assert_close(planned, a.planned_values, rtol=0, atol=1e-5, equal_nan=True)
    predicted = rc.predict(moved, deterministic=True)[0]
    assert predicted.tolist() == rotated_action(a.action, k).tolist()

    world = make_policy("mp-rgl-multistep", env.observation_space, env.action_space, seed=5)
    wa, wb = world.plan(states), world.plan(moved)
    assert (wb.action_values[:, perm] - wa.action_values).abs().max() > 1e-3


def test_world_frame_mp_rgl_with_a_robot_centric_motion_model_still_depends_on_the_origin(env, states):
    """Only both networks on the robot-centric frame make the decision frame-free: with the world
    f_V the values still move with the origin (the setting's counter-example)."""
    p = make_policy("mp-rgl-multistep", env.observation_space, env.action_space, seed=5, motion_frame="robot-centric")
    assert isinstance(p.motion_net, RobotCentricMotionNetwork) and not isinstance(p.value_net, RGLLinearValueNetwork)
    moved = transform_scene(states, 0.0, (0.0, 0.0), (7.5, -3.0))
    assert (p.plan(moved).action_values - p.plan(states).action_values).abs().max() > 1e-3


# --------------------------------------------------------------------------- lean path
def test_lean_plan_equals_reference_for_mp_rgl_rc(env, states):
    """The lean planner routes the robot-centric networks to their own forward: the same actions as
    the reference path, values within 1e-5, with every slot real and with padded slots."""
    p = make_policy("mp-rgl-rc", env.observation_space, env.action_space, seed=2)
    padded = {**states, "mask": states["mask"].copy()}
    padded["mask"][::2, 1:3] = 0.0
    for batch in (states, padded):
        lean = p.plan(batch)
        ref = p.planner.plan(*p.observation_tensors(batch), reference=True)
        assert torch.equal(lean.action, ref.action) and torch.equal(lean.plan_actions, ref.plan_actions)
        torch.testing.assert_close(lean.action_values, ref.action_values, rtol=0, atol=1e-5)
        torch.testing.assert_close(lean.planned_values, ref.planned_values, rtol=0, atol=1e-5, equal_nan=True)
        torch.testing.assert_close(lean.predicted_humans, ref.predicted_humans, rtol=0, atol=1e-5)
        assert lean.forward_calls == ref.forward_calls == 4


# --------------------------------------------------------------------------- settings and files
def test_mp_rgl_rc_settings_bad_frames_rejected_naming_the_value_and_the_shipped_checkpoint_has_them(env):
    p = make_policy("mp-rgl-rc", env.observation_space, env.action_space, seed=0)
    assert isinstance(p, MPRGLRobotCentricPolicy) and not isinstance(p, MPRGLMultistepPolicy)
    assert isinstance(p.value_net, RGLLinearValueNetwork) and isinstance(p.motion_net, RobotCentricMotionNetwork)
    assert (p.depth, p.width, p.value_frame, p.motion_frame) == (2, 2, "robot-centric", "robot-centric")
    with pytest.raises(ValueError, match=r"motion_frame must be one of \['world', 'robot-centric'\], got 'robot'"):
        make_policy("mp-rgl-multistep", env.observation_space, env.action_space, motion_frame="robot")
    with pytest.raises(ValueError, match="motion_frame must be 'robot-centric', got 'world'"):
        make_policy("mp-rgl-rc", env.observation_space, env.action_space, motion_frame="world")
    with pytest.raises(ValueError, match="value_frame must be 'robot-centric', got 'world'"):
        MPRGLRobotCentricPolicy(env.observation_space, env.action_space, value_frame="world")
    from rgl_agent.evaluation.table import LABELS

    assert LABELS["mp-rgl-rc"] == "MP-RGL-Multistep, robot-centric (d=2, w=2)"
    shipped = rgl_agent.load_pretrained("mp-rgl-rc")
    assert type(shipped) is MPRGLRobotCentricPolicy
    assert (shipped.depth, shipped.width, shipped.value_frame, shipped.motion_frame) == (2, 2, "robot-centric",
                                                                                           "robot-centric")


def test_save_load_round_trip_gives_identical_actions(env, states, tmp_path):
    p = make_policy("mp-rgl-rc", env.observation_space, env.action_space, seed=4)
    p.save(tmp_path / "rc.safetensors")
    q = load_policy(tmp_path / "rc.safetensors")
    assert type(q) is MPRGLRobotCentricPolicy and q.settings() == p.settings()
    assert q.settings()["motion_frame"] == "robot-centric"
    a, b = p.plan(states), q.plan(states)
    assert torch.equal(a.action, b.action) and torch.equal(a.action_values, b.action_values)
    # the world-frame MP-RGL with the robot-centric f_P round-trips its setting too
    w = make_policy("mp-rgl-onestep", env.observation_space, env.action_space, seed=4, motion_frame="robot-centric")
    w.save(tmp_path / "w.safetensors")
    w2 = load_policy(tmp_path / "w.safetensors")
    assert isinstance(w2.motion_net, RobotCentricMotionNetwork)
    assert torch.equal(w.plan(states).action, w2.plan(states).action)


def test_a_file_without_motion_frame_loads_as_world(env, states, tmp_path):
    """Files saved before the setting existed (their settings lack motion_frame) load with the
    world-frame f_P: a rewritten file, and a shipped checkpoint."""
    p = make_policy("mp-rgl-multistep", env.observation_space, env.action_space, seed=1)
    p.save(tmp_path / "new.safetensors")
    with safe_open(str(tmp_path / "new.safetensors"), framework="pt") as f:
        meta = json.loads(f.metadata()["rgl_agent"])
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    del meta["settings"]["motion_frame"]
    (tmp_path / "old.safetensors").write_bytes(save_bytes(tensors, metadata={"rgl_agent": json.dumps(meta)}))
    old = load_policy(tmp_path / "old.safetensors")
    assert old.motion_frame == "world" and type(old.motion_net) is MotionNetwork
    assert torch.equal(old.plan(states).action, p.plan(states).action)
    shipped = rgl_agent.load_pretrained("mp-rgl-multistep", seed=0)
    assert isinstance(shipped, MPRGLPolicy) and shipped.motion_frame == "world"


# --------------------------------------------------------------------------- training
def test_train_config_frames_default_to_the_methods_own_and_bad_values_are_rejected():
    rc = TrainConfig(method="mp-rgl-rc")
    assert (rc.value_frame, rc.motion_frame) == ("robot-centric", "robot-centric")
    assert TrainConfig.from_dict(rc.to_dict()) == rc
    assert (TrainConfig().value_frame, TrainConfig().motion_frame) == ("world", "world")
    assert TrainConfig(method="mp-rgl-multistep", motion_frame="robot-centric").motion_frame == "robot-centric"
    with pytest.raises(TrainConfigError,
                       match=r"motion_frame must be one of \['world', 'robot-centric'\] or None, got 'robot'"):
        TrainConfig(motion_frame="robot")
    with pytest.raises(TrainConfigError, match="motion_frame 'robot-centric' applies to the mp-rgl methods only"):
        TrainConfig(method="rgl-linear", motion_frame="robot-centric")
    with pytest.raises(TrainConfigError, match="mp-rgl-rc reads the robot-centric frame.*motion_frame.*got 'world'"):
        TrainConfig(method="mp-rgl-rc", motion_frame="world")
    from rgl_agent.training.cli import build_parser, config_from_args

    cfg = config_from_args(build_parser().parse_args(["--method", "mp-rgl-rc", "--out", "unused"]))
    assert (cfg.method, cfg.value_frame, cfg.motion_frame) == ("mp-rgl-rc", "robot-centric", "robot-centric")
    cfg = config_from_args(build_parser().parse_args(["--method", "mp-rgl-multistep", "--out", "unused",
                                                      "--motion-frame", "robot-centric"]))
    assert (cfg.value_frame, cfg.motion_frame) == ("world", "robot-centric")


def tiny(**kw) -> TrainConfig:
    base = dict(method="mp-rgl-rc", seed=2, il_episodes=6, il_epochs=2, rl_episodes=20, train_batches=3,
                batch_size=20, val_episodes=4, val_interval=10, checkpoint_interval=10, target_update_interval=10,
                num_envs=4, epsilon_decay_episodes=20, async_collection=False)
    base.update(kw)
    return TrainConfig(**base)


def test_motion_loss_is_computed_in_the_robot_centric_frame_and_equals_the_world_frame_error():
    """The prediction/target pair of the loss is in the robot-centric frame (the target is the true
    next state mapped there); a rigid change of frame keeps the squared error."""
    torch.manual_seed(1)
    net = RobotCentricMotionNetwork()
    g = torch.Generator().manual_seed(1)
    robot, humans = torch.randn(6, 9, generator=g), torch.randn(6, 3, 5, generator=g)
    nxt = torch.randn(6, 3, 5, generator=g)
    mask = torch.ones(6, 3)
    pred, target = net.prediction_and_target(robot, humans, mask, nxt)
    torch.testing.assert_close(target, humans_to_robot_frame(robot, nxt))
    torch.testing.assert_close(humans_from_robot_frame(robot, pred), net(robot, humans, mask)[0])
    world_err = ((net(robot, humans, mask)[0] - nxt) ** 2).sum()
    torch.testing.assert_close(((pred - target) ** 2).sum(), world_err, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("method, frames, per_graph", [("mp-rgl-rc", {}, 0),
                                                        ("mp-rgl-multistep", {"motion_frame": "robot-centric"}, 4)])
def test_fused_update_with_the_robot_centric_motion_network_equals_the_eager_one(method, frames, per_graph):
    """The fused pass (mp-rgl-rc: the two robot-centric graphs stacked, one shape and one input;
    world f_V with the robot-centric f_P: first layers per graph) gives the same losses and
    weights as the eager networks."""
    cfg = tiny(method=method, il_epochs=0, rl_episodes=0, val_episodes=0, **frames)
    a = Trainer(cfg, None, progress=False).learn()
    b = Trainer(cfg.replace(fused_update=False), None, progress=False).learn()
    assert a.fused is not None and b.fused is None and len(a.fused.per_graph) == per_graph
    idx = torch.randint(0, len(a.memory), (5, 20), generator=torch.Generator().manual_seed(0))
    la, ma = a._train_on(idx, lambda i: a.memory.mc_value[i])
    lb, mb = b._train_on(idx, lambda i: b.memory.mc_value[i])
    torch.testing.assert_close(torch.stack(la), torch.stack(lb), rtol=1e-5, atol=1e-7)
    torch.testing.assert_close(torch.stack(ma), torch.stack(mb), rtol=1e-5, atol=1e-7)
    assert float(torch.stack(ma).min()) > 0
    sa, sb = a.policy.state_dict(), b.policy.state_dict()
    for k in sa:
        torch.testing.assert_close(sa[k], sb[k], rtol=1e-4, atol=1e-5)


def test_tiny_mp_rgl_rc_run_trains_end_to_end_and_its_best_checkpoint_loads(tmp_path, env, states):
    t = Trainer(tiny(), tmp_path / "run", progress=False)
    assert isinstance(t.motion_net, RobotCentricMotionNetwork) and t.fused is not None
    t.learn()
    assert t.state["stage"] == "done" and t.state["rl_episodes"] == 20
    saved = json.loads((tmp_path / "run" / "config.json").read_text())
    frames = (saved["method"], saved["value_frame"], saved["motion_frame"])
    assert frames == ("mp-rgl-rc", "robot-centric", "robot-centric")
    best = load_policy(tmp_path / "run" / "best.safetensors")
    assert type(best) is MPRGLRobotCentricPolicy and isinstance(best.motion_net, RobotCentricMotionNetwork)
    final = load_policy(tmp_path / "run" / "final.safetensors")
    assert torch.equal(final.plan(states).action, t.policy.plan(states).action)
