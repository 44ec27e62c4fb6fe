"""benchmarks/experiments/generalist: the world mix is a valid training mix for both generalist
variants and covers the generalisation suite's worlds, and variant_env.py gives train.sh the
variant's robot setup."""

from __future__ import annotations

import importlib.util
import json

import pytest
from conftest import REPO

from crowdnav_env import CrowdNavConfig
from rgl_agent.evaluation.suite import GENERALISATION
from rgl_agent.pretrained import VARIANT_ENV
from rgl_agent.training import TrainConfig
from rgl_agent.training.worlds import normalize_worlds, world_configs

HERE = REPO / "benchmarks" / "experiments" / "generalist"
MIX = json.loads((HERE / "worlds.json").read_text())
#: Suite worlds left out of the mix on purpose (README.md: crowd-size extrapolation).
HELD_OUT = ("circle, 20 humans",)


def _variant_env_script():
    spec = importlib.util.spec_from_file_location("variant_env_script", HERE / "variant_env.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("variant", _variant_env_script().GENERALISTS)
def test_the_world_mix_is_a_valid_training_mix_with_obstacle_nodes_for_each_generalist(variant):
    env = CrowdNavConfig.from_kwargs(**VARIANT_ENV[variant])
    config = TrainConfig(method="mp-rgl-rc", env=env, worlds=MIX, obstacle_nodes=True)
    assert config.worlds == normalize_worlds(MIX, env) and len(config.worlds) == len(MIX)
    assert all(c.kinematics == env.kinematics for c in world_configs(config.worlds, env))


def test_the_world_mix_plays_every_suite_world_but_the_held_out_crowd_of_20():
    mixed = world_configs(normalize_worlds(MIX, CrowdNavConfig()), CrowdNavConfig())
    covered = [w.name for w in GENERALISATION if CrowdNavConfig.from_kwargs(**w.env_kwargs()) in mixed]
    assert covered == [w.name for w in GENERALISATION if w.name not in HELD_OUT]
    assert len(covered) == len(MIX)  # no world of the mix outside the suite, none twice


def test_variant_env_gives_each_generalist_its_robot_and_refuses_the_specialist(capsys):
    script = _variant_env_script()
    assert script.main(["unicycle-generalist"]) == 0
    assert json.loads(capsys.readouterr().out) == {"kinematics": "unicycle"}
    assert script.main(["generalist"]) == 0 and json.loads(capsys.readouterr().out) == {}
    assert script.main(["specialist"]) == 2
    assert "expected one variant of ['generalist', 'unicycle-generalist']" in capsys.readouterr().err
