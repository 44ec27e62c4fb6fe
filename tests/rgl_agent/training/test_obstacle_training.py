"""Training with obstacle nodes (``TrainConfig.obstacle_nodes``): a tiny run in CrowdObstacles-v0 end to
end (the replay memory keeps the obstacle edges, the updates run on the hand-written fused update, the
saved policy has obstacle nodes and acts as the trained one), the settings and their validation, the CLI
option. The fused update's gradients and steps against autograd: test_obstacle_fused_update.py."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from crowdnav_env import ENV_IDS, CrowdNavConfig
from crowdnav_env.gym_env import CrowdNavEnv
from rgl_agent.policies import load_policy, make_policy
from rgl_agent.training import ReplayMemory, TrainConfig, Trainer
from rgl_agent.training.cli import build_parser, config_from_args
from rgl_agent.training.fused import can_fuse
from rgl_agent.training.updates import Updater

OBSTACLE_WORLD = CrowdNavConfig.from_kwargs(**ENV_IDS["CrowdObstacles-v0"], time_limit=8.0)


def _tiny(**kw) -> TrainConfig:
    base = dict(method="mp-rgl-onestep", seed=5, il_episodes=2, il_epochs=1, rl_episodes=2, train_batches=3,
                batch_size=16, val_episodes=2, val_interval=2, checkpoint_interval=2, target_update_interval=2,
                num_envs=2, epsilon_decay_episodes=2, env=OBSTACLE_WORLD, obstacle_nodes=True)
    base.update(kw)
    return TrainConfig(**base)


def test_tiny_obstacle_node_run_stores_edges_and_saves_a_policy_that_acts_the_same(tmp_path):
    trainer = Trainer(_tiny(), tmp_path / "run", progress=False)  # async collection: the worker builds f_o too
    assert trainer.fused is not None and trainer.value_net.obstacle_nodes
    trainer.learn()
    m = trainer.memory
    n = len(m)
    assert n > 0 and m.obstacle_slots == trainer.envs[0].observation_space["obstacles"].shape[0]
    real = m.obstacle_mask[:n] > 0.5
    assert bool((real.sum(dim=1) >= 9).all())  # at least 3 obstacles of 3 edges in every stored state
    assert not m.obstacles[:n][~real].any()  # padding rows stay zero
    policy = load_policy(tmp_path / "run" / "final.safetensors")
    assert policy.obstacle_nodes and set(policy.state_dict()) == set(trainer.policy.state_dict())
    env = CrowdNavEnv(**{k: v for k, v in OBSTACLE_WORLD.to_dict().items() if k != "robot_num"})
    obs, _ = env.reset(seed=11)
    for _ in range(8):
        action = policy.predict(obs, deterministic=True)[0]
        assert action == trainer.policy.predict(obs, deterministic=True)[0]
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            break


def test_obstacle_node_updates_read_the_stored_edges_on_both_update_paths():
    env = CrowdNavEnv(**{k: v for k, v in OBSTACLE_WORLD.to_dict().items() if k != "robot_num"})
    policy = make_policy("mp-rgl-onestep", env.observation_space, env.action_space, seed=0, obstacle_nodes=True)
    plain = make_policy("mp-rgl-onestep", env.observation_space, env.action_space, seed=0)
    assert can_fuse(policy.value_net, policy.motion_net) and can_fuse(plain.value_net, plain.motion_net)
    memory = ReplayMemory(64, env.observation_space["humans"].shape[0], env.observation_space["obstacles"].shape[0])
    obs, _ = env.reset(seed=0)
    rows = {k: torch.as_tensor(np.stack([obs[k]] * 4)) for k in obs}
    batch = {**rows, **{f"next_{k}": v for k, v in rows.items() if k in ("robot", "humans", "mask")},
             "reward": torch.zeros(4), "done": torch.zeros(4), "mc_value": torch.ones(4)}
    idx = memory.push(batch)
    torch.testing.assert_close(memory.obstacles[idx], rows["obstacles"])
    edges = memory.obstacles_of(idx)
    for fused in (True, False):  # the hand-written update and autograd on the eager networks
        policy = make_policy("mp-rgl-onestep", env.observation_space, env.action_space, seed=0, obstacle_nodes=True)
        updater = Updater(policy, memory, _tiny(fused_update=fused))
        assert (updater.fused is not None) == fused
        with torch.no_grad():
            v = updater.value(policy.value_net, memory.robot[idx], memory.humans[idx], memory.mask[idx], *edges)
            v_none = updater.value(policy.value_net, memory.robot[idx], memory.humans[idx], memory.mask[idx])
        assert not torch.equal(v, v_none)
        f_o = policy.value_net.graph.f_o[0].weight
        before = f_o.detach().clone()
        updater.update(idx, memory.mc_value[idx])
        assert not torch.equal(f_o.detach(), before)  # the obstacle embedding receives gradients
    state = memory.state_dict()
    other = ReplayMemory(64, memory.slots, memory.obstacle_slots)
    other.load_state_dict(state)
    torch.testing.assert_close(other.obstacles[: len(other)], memory.obstacles[: len(memory)])
    with pytest.raises(ValueError, match=r"obstacle_slots\): checkpoint \(64, 5, 36\) vs \(64, 5, 0\)"):
        ReplayMemory(64, memory.slots).load_state_dict(state)


def test_obstacle_settings_are_validated_and_default_off():
    assert TrainConfig().obstacle_nodes is False
    d = _tiny().to_dict()
    assert TrainConfig.from_dict(d) == _tiny()
    for key in ("obstacle_nodes", "obstacle_range"):  # a run saved before the option: the paper's networks
        del d[key]
    assert TrainConfig.from_dict(d).obstacle_nodes is False
    with pytest.raises(ValueError, match="obstacle_nodes applies to rgl-linear and the mp-rgl methods, not "
                                         "'lm-sarl-linear'"):
        _tiny(method="lm-sarl-linear")
    with pytest.raises(ValueError, match=r"obstacle_range must be a finite number > 0 \(m\), got 0.0"):
        _tiny(obstacle_range=0.0)


def test_crowdnav_train_turns_obstacle_nodes_on_by_flag(tmp_path):
    args = build_parser().parse_args(["--method", "rgl-linear", "--out", str(tmp_path), "--obstacle-nodes", "true",
                                      "--obstacle-range", "2.5", "--env", '{"scenario": "obstacle_field"}'])
    cfg = config_from_args(args)
    assert cfg.obstacle_nodes is True and cfg.obstacle_range == 2.5 and cfg.env.scenario == "obstacle_field"
