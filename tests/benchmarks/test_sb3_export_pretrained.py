"""benchmarks/experiments/sb3/export_pretrained.py ships the model a run's eval.json is about."""

from __future__ import annotations

import importlib.util
import json

import gymnasium as gym
import numpy as np
from conftest import REPO
from stable_baselines3 import PPO

import crowdnav_env  # noqa: F401  (registers the ids)
from rgl_agent.sb3.policy import load_sb3_weights
from rgl_agent.sb3.train import SB3TrainConfig, train

EXPORT = REPO / "benchmarks" / "experiments" / "sb3" / "export_pretrained.py"


def _load_export():
    """The script as a module, loaded by path (``benchmarks/`` is not a package)."""
    spec = importlib.util.spec_from_file_location("export_pretrained_script", EXPORT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_select_best_run_ships_its_best_checkpoint_with_its_validation(tmp_path):
    run, dest = tmp_path / "run", tmp_path / "dest"
    dest.mkdir()
    config = SB3TrainConfig(algo="ppo", extractor="rgl", seed=4, total_steps=384, n_envs=2, vec_env="dummy",
                            checkpoint_every=128, log_every=128, eval_episodes=3, select_best=True,
                            algo_kwargs={"n_steps": 64, "batch_size": 64, "n_epochs": 1})
    result = train(config, run)
    _load_export().main([str(run), "--dest", str(dest)])
    record = json.loads((dest / "ppo-rgl-seed4.json").read_text())
    # compared as JSON text: a summary without successes holds NaN (extra time), which is != itself
    assert record["model"] == "best.zip" and json.dumps(record["validation"]) == json.dumps(result)
    shipped = load_sb3_weights(dest / "ppo-rgl-seed4.safetensors")
    best = PPO.load(run / "best.zip", device="cpu")
    assert best.num_timesteps == result["num_timesteps"]
    env = gym.make("CrowdCircle-v0")
    obs = [env.reset(seed=s)[0] for s in range(2000, 2016)]
    batch = {k: np.stack([o[k] for o in obs]) for k in obs[0]}
    np.testing.assert_array_equal(shipped.predict(batch)[0], best.predict(batch, deterministic=True)[0])
