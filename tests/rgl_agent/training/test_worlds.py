"""Training on a mix of worlds: validation of the mix, the seed -> world draw, padded
observations, a tiny run on two worlds that trains and resumes, and ``crowdnav-train --worlds``."""

from __future__ import annotations

import csv
import hashlib
import importlib.util
import json

import numpy as np
import pytest
from conftest import DATA

from crowdnav_env import CrowdNavConfig
from crowdnav_env.gym_env import CrowdNavEnv
from rgl_agent.training import TrainConfig, Trainer
from rgl_agent.training.cli import main as cli_main
from rgl_agent.training.config import TrainConfigError
from rgl_agent.training.seeding import PHASE_RL, episode_seed
from rgl_agent.training.worlds import (
    WeightedWorlds,
    make_mix_envs,
    normalize_worlds,
    validation_worlds,
    world_of_episode,
)

_spec = importlib.util.spec_from_file_location("make_training_golden", DATA / "make_training_golden.py")
golden = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(golden)

MIX = ((1.0, {"human_num": 2}), (1.0, {"env_id": "CrowdCorridor-v0", "human_num": 4}))


def test_world_draw_is_a_function_of_the_episode_seed_with_the_weights_frequencies():
    seeds = [episode_seed(3, PHASE_RL, i) for i in range(4000)]
    draws = [world_of_episode((1.0, 3.0), s) for s in seeds]
    assert draws == [world_of_episode((1.0, 3.0), s) for s in seeds]  # no hidden state
    assert abs(np.mean(draws) - 0.75) < 0.03  # P(world 1) = 3 / 4
    assert {world_of_episode((2.0,), s) for s in seeds[:50]} == {0}
    assert [world_of_episode((1.0, 3.0), episode_seed(4, PHASE_RL, i)) for i in range(40)] != draws[:40]


def test_mix_env_plays_the_drawn_world_padded_to_the_largest_counts():
    worlds = normalize_worlds(MIX, CrowdNavConfig())
    env = make_mix_envs(worlds, CrowdNavConfig(), 1)[0]
    space = env.observation_space
    assert space["humans"].shape == (4, 5) and space["obstacles"].shape == (2, 4) and space["mask"].shape == (4,)
    seen = set()
    for seed in range(10_000, 10_040):
        obs, info = env.reset(seed=seed)
        world = WeightedWorlds((1.0, 1.0))(seed)
        assert info["world"] == world == env.world
        own = CrowdNavEnv(**({"human_num": 2} if world == 0 else {"scenario": "corridor", "circle_radius": 5.0,
                                                                   "human_num": 4}))
        want, _ = own.reset(seed=seed)
        n = want["humans"].shape[0]
        np.testing.assert_array_equal(obs["humans"][:n], want["humans"])
        np.testing.assert_array_equal(obs["humans"][n:], 0.0)
        np.testing.assert_array_equal(obs["mask"], np.pad(want["mask"], (0, 4 - n)))
        if world == 0:  # no obstacles in this world: all padding
            assert not obs["obstacle_mask"].any() and not obs["obstacles"].any()
        else:
            np.testing.assert_array_equal(obs["obstacles"], want["obstacles"])
        assert space.contains(obs)
        seen.add(world)
    assert seen == {0, 1}


def test_validation_mix_spreads_the_seeds_over_the_worlds_in_order():
    choose = validation_worlds([100, 101, 102, 103, 104], 2)
    assert [choose(s) for s in (100, 101, 102, 103, 104)] == [0, 1, 0, 1, 0]
    with pytest.raises(ValueError, match="999"):
        choose(999)


@pytest.mark.parametrize("worlds, names", [
    (((1.0, {"human_num": 2}), (0.0, {"human_num": 3})), "worlds[1]: the weight"),
    (((1.0, {"human_num": 2}), (-1.0, {})), "worlds[1]: the weight"),
    (((float("nan"), {}),), "worlds[0]: the weight"),
    (((1.0, {"human_numm": 2}),), "worlds[0].*human_numm"),
    (((1.0, {"env_id": "CrowdMoon-v0"}),), "worlds[0]: env_id"),
    (((1.0, {}), (1.0, {"kinematics": "unicycle"})), "worlds[1]: kinematics"),
    (((1.0, {"time_step": 0.1}),), "worlds[0]: time_step"),
    (((1.0,),), "worlds[0] must be a"),
    ((1.0, {"human_num": 2}), "worlds[0] must be a"),
])
def test_a_bad_mix_is_refused_naming_the_entry(worlds, names):
    with pytest.raises(TrainConfigError, match=names.replace("[", r"\[").replace("]", r"\]")):
        TrainConfig(worlds=worlds)


def test_the_mix_round_trips_through_config_json_read_only(tmp_path):
    cfg = TrainConfig(worlds=MIX)
    cfg.save(tmp_path / "config.json")
    saved = json.loads((tmp_path / "config.json").read_text())["worlds"]
    assert saved == [[1.0, {"human_num": 2}], [1.0, {"env_id": "CrowdCorridor-v0", "human_num": 4}]]
    assert TrainConfig.load(tmp_path / "config.json") == cfg
    with pytest.raises(TypeError):
        cfg.worlds[0][1]["human_num"] = 9  # the validated copy is read-only
    assert TrainConfig().worlds == () and TrainConfig().to_dict()["worlds"] == []


def _rows(path):
    with open(path, newline="") as f:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(f)]


def _digest(policy):
    return {k: hashlib.sha256(v.contiguous().numpy().tobytes()).hexdigest() for k, v in policy.state_dict().items()}


def test_a_tiny_run_on_two_worlds_trains_and_resumes_to_the_same_run(tmp_path):
    cfg = golden.config("rgl-linear", worlds=MIX)
    whole = Trainer(cfg, tmp_path / "whole", progress=False).learn()
    assert whole.state.stage == "done" and (tmp_path / "whole" / "final.safetensors").is_file()
    episodes = _rows(tmp_path / "whole" / "episodes.csv")
    assert len(episodes) == cfg.il_episodes + cfg.rl_episodes
    assert {world_of_episode((1.0, 1.0), int(r["seed"])) for r in episodes if r["phase"] == "rl"} == {0, 1}
    first = Trainer(cfg, tmp_path / "split", progress=False).learn(stop_after_s=0.0)
    assert first.stopped_early
    resumed = Trainer.load(tmp_path / "split", progress=False).learn()
    assert _rows(tmp_path / "split" / "episodes.csv") == episodes
    assert _digest(resumed.policy) == _digest(whole.policy)


def test_cli_trains_on_a_mix_given_as_json_and_refuses_bad_json(tmp_path, capsys):
    out = tmp_path / "cli"
    args = ["--method", "rgl-linear", "--out", str(out), "--il-episodes", "2", "--il-epochs", "1",
            "--rl-episodes", "2", "--train-batches", "2", "--val-episodes", "2", "--num-envs", "2", "--no-progress",
            "--async-collection", "false"]
    worlds = '[[1, {"human_num": 2}], [2, {"env_id": "CrowdDoorway-v0", "human_num": 3}]]'
    assert cli_main(args + ["--worlds", worlds]) == 0
    assert TrainConfig.load(out / "config.json").worlds[1] == (2.0, {"env_id": "CrowdDoorway-v0", "human_num": 3})
    capsys.readouterr()
    assert cli_main(args + ["--overwrite", "--worlds", "[[1, {"]) == 2
    assert "--worlds" in capsys.readouterr().err
    assert cli_main(args + ["--overwrite", "--worlds", '[[0, {"human_num": 2}]]']) == 2
    assert "worlds[0]: the weight" in capsys.readouterr().err
