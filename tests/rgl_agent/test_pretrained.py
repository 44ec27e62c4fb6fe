"""rgl_agent.pretrained's checkpoint variants: file names, listing, loading a tiny trained
checkpoint shipped under a variant name (in a temporary pretrained folder), and the errors."""

from __future__ import annotations

import pytest
import torch

import rgl_agent.pretrained as pretrained
from crowdnav_env import CrowdNavConfig
from crowdnav_env.gym_env import CrowdNavEnv
from rgl_agent import load_policy, load_pretrained
from rgl_agent.evaluation import PolicySpec
from rgl_agent.pretrained import (
    PRETRAINED_NAMES,
    VARIANT_ENV,
    VARIANTS,
    available,
    available_variants,
    checkpoint_stem,
    metadata,
    parse_checkpoint_name,
)
from rgl_agent.training import TrainConfig, Trainer
from rgl_agent.training.report import ship_run

#: A unicycle robot on two worlds, one with static obstacles, with obstacle nodes: the
#: unicycle-generalist recipe (benchmarks/experiments/generalist) at the smallest schedule.
TINY_UNICYCLE_MIX = dict(
    method="rgl-linear", seed=3, il_episodes=2, il_epochs=1, rl_episodes=2, train_batches=2, batch_size=8,
    val_interval=2, val_episodes=2, num_envs=2, async_collection=False, checkpoint_interval=2, obstacle_nodes=True,
    env=CrowdNavConfig(kinematics="unicycle"),
    worlds=((1.0, {"human_num": 2}), (1.0, {"env_id": "CrowdCorridor-v0", "human_num": 2})),
)


@pytest.fixture(scope="module")
def shipped_variant(tmp_path_factory):
    """(pretrained folder, run folder): a tiny unicycle mix run shipped as ``unicycle-generalist``."""
    root = tmp_path_factory.mktemp("variant")
    run = root / "run"
    Trainer(TrainConfig(**TINY_UNICYCLE_MIX), run, progress=False).learn()
    ship_run(run, None, "tiny test run", root / "pretrained", variant="unicycle-generalist")
    return root / "pretrained", run


@pytest.fixture
def in_tmp_pretrained(shipped_variant, monkeypatch):
    """The module reads the temporary pretrained folder instead of the shipped one."""
    monkeypatch.setattr(pretrained, "pretrained_dir", lambda: shipped_variant[0])
    return shipped_variant


def test_specialist_files_keep_their_names_and_other_variants_put_theirs_before_the_seed():
    assert checkpoint_stem("rgl-linear", 2) == "rgl-linear-seed2"
    assert checkpoint_stem("rgl-linear", 2, "generalist") == "rgl-linear-generalist-seed2"
    assert checkpoint_stem("mp-rgl-rc", 0, "unicycle-generalist") == "mp-rgl-rc-unicycle-generalist-seed0"
    for name in PRETRAINED_NAMES:
        for variant in VARIANTS:
            assert parse_checkpoint_name(checkpoint_stem(name, 7, variant) + ".safetensors") == (name, variant, 7)
    for other in ("rgl-linear-seed2.json", "sarl-seed0.safetensors", "rgl-linear-big-seed0.safetensors",
                  "rgl-linear-seedx.safetensors"):
        assert parse_checkpoint_name(other) is None


def test_available_still_lists_the_specialists_and_available_variants_every_variant():
    every = available_variants()
    assert list(every) == list(VARIANTS)
    assert available() == every["specialist"] == available("specialist")
    assert all(set(by_name) == set(PRETRAINED_NAMES) - {"orca"} for by_name in every.values())


def test_a_tiny_run_shipped_as_a_variant_loads_back_by_variant_with_its_weights(in_tmp_pretrained):
    folder, run = in_tmp_pretrained
    assert sorted(p.name for p in folder.iterdir()) == ["rgl-linear-unicycle-generalist-seed3.json",
                                                        "rgl-linear-unicycle-generalist-seed3.safetensors"]
    assert available("unicycle-generalist")["rgl-linear"] == [3]
    assert available()["rgl-linear"] == [] and available("generalist")["rgl-linear"] == []
    policy = load_pretrained("rgl-linear", variant="unicycle-generalist")
    want = load_policy(run / "best.safetensors")
    assert policy.config.kinematics == "unicycle" and policy.method == "rgl-linear"
    for key, value in want.state_dict().items():
        assert torch.equal(policy.state_dict()[key], value), key
    record = metadata("rgl-linear", seed=3, variant="unicycle-generalist")
    assert record["variant"] == "unicycle-generalist" and record["note"] == "tiny test run"
    assert record["train_config"]["worlds"] == [[w, dict(s)] for w, s in TINY_UNICYCLE_MIX["worlds"]]


def test_a_variant_spec_acts_with_its_robot_and_is_named_by_its_variant(in_tmp_pretrained):
    spec = PolicySpec("rgl-linear", variant="unicycle-generalist")
    assert spec.row == "rgl-linear (unicycle-generalist)"
    assert dict(spec.env_overrides) == dict(VARIANT_ENV["unicycle-generalist"]) == {"kinematics": "unicycle"}
    env = CrowdNavEnv(scenario="corridor", circle_radius=5.0, human_num=3, **spec.env_overrides)
    obs, _ = env.reset(seed=5)
    action, _ = spec.build(env).predict(obs, deterministic=True)
    assert env.action_space.contains(action)
    with pytest.raises(ValueError, match="steers a unicycle robot, but the env's kinematics is 'holonomic'"):
        PolicySpec("rgl-linear", variant="unicycle-generalist", env_overrides={"kinematics": "holonomic"}).build(
            CrowdNavEnv())


def test_a_variant_that_is_not_shipped_is_a_missing_file_naming_the_variant(in_tmp_pretrained):
    with pytest.raises(FileNotFoundError, match="'rgl-linear' \\(variant 'generalist'\\)"):
        load_pretrained("rgl-linear", variant="generalist")
    with pytest.raises(FileNotFoundError, match="shipped seeds: \\[3\\]"):
        load_pretrained("rgl-linear", seed=0, variant="unicycle-generalist")


@pytest.mark.parametrize("call", [
    lambda: load_pretrained("rgl-linear", variant="generalists"),
    lambda: available("Generalist"),
    lambda: metadata("rgl-linear", variant=""),
    lambda: PolicySpec("rgl-linear", variant="unicycle"),
], ids=["load_pretrained", "available", "metadata", "PolicySpec"])
def test_an_unknown_variant_is_refused_naming_the_valid_ones(call):
    with pytest.raises(ValueError, match="unknown checkpoint variant .*; valid variants are \\['specialist', "
                                         "'generalist', 'unicycle-generalist'\\]"):
        call()


def test_orca_has_no_variants_and_a_file_takes_none():
    with pytest.raises(ValueError, match="orca has no trained variants"):
        load_pretrained("orca", variant="generalist")
    with pytest.raises(ValueError, match="orca has no trained variants"):
        PolicySpec("orca", variant="generalist")
    from rgl_agent.evaluation import resolve_policy

    with pytest.raises(ValueError, match="variant 'generalist' picks a shipped checkpoint"):
        resolve_policy("some/run/best.safetensors", variant="generalist")
