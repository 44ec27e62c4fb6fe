"""benchmarks/experiments/sweep/overhead.py's literal baseline: each trial as a crowdnav-train
process of this checkout, training the same policy as the strict (in-process) baseline."""

from __future__ import annotations

import importlib.util
import os

from conftest import REPO

from rgl_agent.sweep import SweepGrid

OVERHEAD = REPO / "benchmarks" / "experiments" / "sweep" / "overhead.py"
TINY = {"il_episodes": 2, "il_epochs": 1, "rl_episodes": 2, "num_envs": 2, "val_episodes": 1, "train_batches": 2,
        "batch_size": 8, "async_collection": False, "env.time_limit": 6.0}


def _load_overhead():
    """The script as a module, loaded by path (``benchmarks/`` is not a package)."""
    spec = importlib.util.spec_from_file_location("sweep_overhead_script", OVERHEAD)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_commands_run_this_checkouts_crowdnav_train_and_train_the_in_process_baselines_policies(tmp_path):
    overhead = _load_overhead()
    assert overhead.command_env()["PYTHONPATH"].split(os.pathsep)[0] == str(REPO)
    assert overhead.TRAIN_PROGRAM[1:] == ["-m", "rgl_agent.training.cli"]
    trials = SweepGrid.from_mapping({"methods": ["rgl-linear"], "seeds": [0, 1], "settings": TINY}).trials()
    walls = overhead.hand_commands(trials, tmp_path / "commands")
    assert len(walls) == 2 and all(w > 0 for w in walls)
    overhead.hand_in_process(trials, tmp_path / "in_process")
    assert overhead.same_policies(trials, [tmp_path / "commands", tmp_path / "in_process"])
    other = (tmp_path / "in_process" / trials[1].name / "final.safetensors").read_bytes()
    (tmp_path / "commands" / trials[0].name / "final.safetensors").write_bytes(other)  # seed 1's policy as seed 0's
    assert not overhead.same_policies(trials, [tmp_path / "commands", tmp_path / "in_process"])
