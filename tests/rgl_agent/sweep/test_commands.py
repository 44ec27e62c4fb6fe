"""The crowdnav-train command line of a sweep's trial: it parses back to the trial's configuration,
and run as a process it trains the same policy as the trainer in this process."""

from __future__ import annotations

import subprocess
import sys

import pytest
from conftest import REPO

from rgl_agent.sweep import SweepGrid
from rgl_agent.sweep.commands import option_value, train_argv
from rgl_agent.training.cli import build_parser, config_from_args
from rgl_agent.training.trainer import Trainer


def _parsed(argv: list[str]):
    return config_from_args(build_parser().parse_args(argv))


def test_every_setting_type_of_a_grid_parses_back_to_the_trials_exact_config():
    grid = SweepGrid.from_mapping({
        "methods": ["rgl-linear", "mp-rgl-multistep"], "seeds": [0, 3],
        "settings": {"il_episodes": 2, "rl_lr": [0.001, 1e-4 / 3], "async_collection": False, "planning_depth": None,
                     "planning_width": 2, "graph_init": "normal", "value_frame": None, "mask_terminal": True,
                     "env.human_num": 3, "env.time_limit": 8.0, "env.randomize_attributes": True}})
    trials = grid.trials()
    assert len(trials) == 8
    for t in trials:
        argv = train_argv(t, f"/tmp/{t.name}")
        assert argv[argv.index("--out") + 1] == f"/tmp/{t.name}" and "--no-progress" in argv
        assert _parsed(argv) == t.config, t.name


def test_a_worlds_setting_is_given_as_the_json_list_crowdnav_train_reads():
    worlds = [[1, {"env_id": "CrowdCorridor-v0"}], [2, {"human_num": 3}]]
    grid = SweepGrid.from_mapping({"methods": ["rgl-linear"], "seeds": [1], "settings": {"worlds": [worlds]}})
    (trial,) = grid.trials()
    assert _parsed(train_argv(trial, "unused")) == trial.config


@pytest.mark.parametrize(("value", "text"), [(True, "true"), (False, "false"), (None, "none"), (3, "3"),
                                              (0.1, "0.1"), (1e-4 / 3, repr(1e-4 / 3)), ("ego", "ego"),
                                              ([[1, {"b": 2, "a": 1}]], '[[1, {"a": 1, "b": 2}]]')])
def test_option_value_writes_what_the_crowdnav_train_parser_reads(value, text):
    assert option_value(value) == text


def test_the_command_run_as_a_process_trains_the_same_policy_as_the_trainer_in_process(tmp_path):
    tiny = {"il_episodes": 2, "il_epochs": 1, "rl_episodes": 2, "num_envs": 2, "val_episodes": 1, "train_batches": 2,
            "batch_size": 8, "async_collection": False, "env.time_limit": 6.0}
    (trial,) = SweepGrid.from_mapping({"methods": ["rgl-linear"], "seeds": [4], "settings": tiny}).trials()
    Trainer(trial.config, tmp_path / "in_process", progress=False).learn()
    r = subprocess.run([sys.executable, "-m", "rgl_agent.training.cli", *train_argv(trial, tmp_path / "command")],
                       cwd=REPO, capture_output=True, text=True, timeout=300, check=False)
    assert r.returncode == 0, r.stderr[-2000:]
    assert ((tmp_path / "command" / "final.safetensors").read_bytes()
            == (tmp_path / "in_process" / "final.safetensors").read_bytes())
