"""The SB3 training entry point: run folder contents, resume, refusal of another config, the loader."""

from __future__ import annotations

import csv
import json

import gymnasium as gym
import numpy as np
import pytest

import crowdnav_env
from rgl_agent.evaluation import evaluate
from rgl_agent.sb3 import load_sb3_policy
from rgl_agent.sb3.policy import infer_algo
from rgl_agent.sb3.train import ConfigMismatchError, SB3TrainConfig, main, train

TINY_PPO = {"n_steps": 64, "batch_size": 64, "n_epochs": 1}


def _tiny(**kw) -> SB3TrainConfig:
    base = {"algo": "ppo", "extractor": "rgl", "seed": 0, "total_steps": 512, "n_envs": 2, "vec_env": "dummy",
            "checkpoint_every": 128, "log_every": 128, "eval_episodes": 3, "algo_kwargs": TINY_PPO}
    return SB3TrainConfig(**{**base, **kw})


def _rows(path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_a_tiny_run_writes_every_file(tmp_path):
    config = _tiny(bc_episodes=2, bc_epochs=1, progress_reward=1.0)
    result = train(config, tmp_path)
    for name in ("config.json", "progress.csv", "bc.json", "timing.json", "model.zip", "eval.json",
                 "checkpoint/state.json", "sb3_log/segment-00/progress.csv"):
        assert (tmp_path / name).is_file(), name
    saved = json.loads((tmp_path / "config.json").read_text())
    assert saved["resolved"]["gamma"] == pytest.approx(0.974004, abs=1e-6)
    assert saved["resolved"]["algo_kwargs"]["n_steps"] == 64 and saved["resolved"]["algo_kwargs"]["ent_coef"] == 0.01
    assert [int(r["timesteps"]) for r in _rows(tmp_path / "progress.csv")] == [128, 256, 384, 512]
    ev = json.loads((tmp_path / "eval.json").read_text())
    assert (json.dumps(ev) == json.dumps(result) and ev["seeds"] == crowdnav_env.benchmark_seeds("val")[:3]
            and ev["num_timesteps"] == 512)
    s = ev["summary"]
    assert s["episodes"] == 3 and s["success"] + s["collision"] + s["timeout"] == pytest.approx(1.0)
    assert json.dumps(train(config, tmp_path)) == json.dumps(result)  # a finished run is not redone


def test_rerunning_after_an_interruption_resumes_from_the_checkpoint(tmp_path):
    config = _tiny()
    assert train(config, tmp_path, stop_at_step=256) is None
    state = json.loads((tmp_path / "checkpoint/state.json").read_text())
    assert state["step"] == 256 and not (tmp_path / "model.zip").exists()
    assert sorted(p.name for p in (tmp_path / "checkpoint").iterdir()) == ["model-256.zip", "state.json"]
    result = train(config, tmp_path)
    assert result["num_timesteps"] == 512
    steps = [int(r["timesteps"]) for r in _rows(tmp_path / "progress.csv")]
    assert steps == [128, 256, 384, 512]  # rows past the checkpoint were dropped, none repeated
    assert (tmp_path / "sb3_log/segment-01/progress.csv").is_file()


def test_off_policy_resume_restores_the_replay_buffer(tmp_path):
    config = _tiny(algo="dqn", total_steps=256, n_envs=1, checkpoint_every=64,
                   algo_kwargs={"buffer_size": 1000, "learning_starts": 32, "train_freq": 4})
    assert train(config, tmp_path, stop_at_step=128) is None
    names = sorted(p.name for p in (tmp_path / "checkpoint").iterdir())
    assert names == ["model-128.zip", "replay-128.pkl", "state.json"]
    assert train(config, tmp_path)["num_timesteps"] == 256


def test_another_config_on_the_same_folder_is_refused_by_key(tmp_path):
    train(_tiny(total_steps=128), tmp_path, stop_at_step=0)
    with pytest.raises(ConfigMismatchError, match="seed: 0 in the folder, 1 now"):
        train(_tiny(total_steps=128, seed=1), tmp_path)
    code = None
    try:
        main(["--out", str(tmp_path), "--seed", "2", "--total-steps", "128"])
    except SystemExit as e:
        code = e.code
    assert code == 2


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"algo": "trpo"}, "algo must be one of"),
        ({"extractor": "cnn"}, "extractor must be one of"),
        ({"total_steps": 0}, "total_steps"),
        ({"progress_reward": -1.0}, "progress_reward"),
        ({"algo": "dqn", "action_type": "continuous"}, "dqn needs discrete"),
        ({"algo": "sac", "action_type": "discrete"}, "sac needs continuous"),
        ({"eval_episodes": 101}, "eval_episodes"),
        ({"select_best": 1}, "select_best must be True or False"),
        ({"lr_final": 0.0}, "lr_final must be a number > 0"),
    ],
)
def test_bad_settings_are_refused_by_name(kwargs, message):
    with pytest.raises(ValueError, match=message):
        _tiny(**kwargs)


def test_saved_model_loads_as_a_policy_with_identical_predictions(tmp_path):
    config = _tiny(total_steps=128)
    train(config, tmp_path)
    policy = load_sb3_policy(tmp_path / "model.zip")
    assert policy.algo == "ppo" and infer_algo(tmp_path / "model.zip") == "ppo"
    from stable_baselines3 import PPO

    model = PPO.load(tmp_path / "model.zip", device="cpu")
    env = gym.make("CrowdCircle-v0")
    obs = [env.reset(seed=s)[0] for s in (100, 101, 102)]
    batch = {k: np.stack([o[k] for o in obs]) for k in obs[0]}
    np.testing.assert_array_equal(policy.predict(batch)[0], model.predict(batch, deterministic=True)[0])
    assert policy.predict(obs[0])[0].shape == ()
    with pytest.raises(TypeError, match=r"\(obs, info\)"):
        policy.predict(env.reset(seed=0))
    with pytest.raises(FileNotFoundError):
        load_sb3_policy(tmp_path / "missing.zip")


def test_tiny_bc_and_progress_ppo_beats_a_random_policy_on_20_val_seeds(tmp_path):
    """~20 s: 60 ORCA demonstrations, BC, 4096 PPO steps with progress shaping."""
    config = _tiny(total_steps=4096, bc_episodes=60, bc_epochs=20, progress_reward=1.0, checkpoint_every=4096,
                   log_every=1024, eval_episodes=20, algo_kwargs={"n_steps": 256, "batch_size": 256, "n_epochs": 4})
    learned = train(config, tmp_path)["summary"]

    class Random:
        rng = np.random.default_rng(0)

        def predict(self, obs, deterministic=True):
            return self.rng.integers(0, 81, size=len(obs["robot"])), None

    env = {**crowdnav_env.ENV_IDS[config.env_id], **config.env_kwargs}
    random = evaluate(Random(), crowdnav_env.benchmark_seeds("val")[:20], env).summary
    # random actions never reach the goal here; the warm-started learner does in some episodes
    # (it also collides more than the random walker, which mostly times out: its return is not higher)
    assert random["success"] == 0.0 and learned["success"] >= 0.1


@pytest.mark.parametrize(("algo", "extractor"), [("sac", "attention"), ("dqn", "mlp")])
def test_off_policy_algorithms_run_with_bc_and_shaping_to_an_evaluation(tmp_path, algo, extractor):
    config = _tiny(algo=algo, extractor=extractor, total_steps=128, n_envs=1, bc_episodes=2, bc_epochs=1,
                   progress_reward=0.5, algo_kwargs={"buffer_size": 500, "learning_starts": 32, "batch_size": 32})
    result = train(config, tmp_path)
    assert json.loads((tmp_path / "config.json").read_text())["resolved"]["action_type"] == (
        "continuous" if algo == "sac" else "discrete")
    assert result["summary"]["episodes"] == 3 and load_sb3_policy(tmp_path / "model.zip").algo == algo


def test_select_best_writes_the_validation_curve_and_evaluates_the_best_model(tmp_path):
    config = _tiny(select_best=True)
    result = train(config, tmp_path)
    rows = _rows(tmp_path / "val.csv")
    assert [int(r["timesteps"]) for r in rows] == [0, 128, 256, 384, 512]  # every checkpoint, and the start
    returns = [float(r["avg_return"]) for r in rows]
    assert [r["best"] for r in rows] == ["1" if v > max(returns[:i], default=-np.inf) else "0"
                                         for i, v in enumerate(returns)]
    best = [r for r in rows if r["best"] == "1"][-1]
    assert result["num_timesteps"] == int(best["timesteps"]) and (tmp_path / "best.zip").is_file()
    assert result["summary"]["avg_return"] == pytest.approx(float(best["avg_return"]), rel=1e-5)
    state = json.loads((tmp_path / "checkpoint/state.json").read_text())
    assert sorted(p.name for p in (tmp_path / "checkpoint").iterdir()) == sorted(
        ["model-512.zip", state["best_file"], "state.json"])
    assert json.loads((tmp_path / "timing.json").read_text())["val_s"] > 0


def test_select_best_resumes_without_repeating_validation_rows(tmp_path):
    config = _tiny(select_best=True)
    assert train(config, tmp_path, stop_at_step=256) is None
    before = _rows(tmp_path / "val.csv")
    assert [int(r["timesteps"]) for r in before] == [0, 128, 256]
    train(config, tmp_path)
    after = _rows(tmp_path / "val.csv")
    assert after[:3] == before and [int(r["timesteps"]) for r in after] == [0, 128, 256, 384, 512]


def test_lr_final_decays_the_learning_rate_linearly_over_the_run(tmp_path):
    config = _tiny(lr_final=3e-5, algo_kwargs={**TINY_PPO, "learning_rate": 3e-4})
    train(config, tmp_path, stop_at_step=256)
    train(config, tmp_path)  # the schedule counts the whole run across the resume
    logged = [float(r["train/learning_rate"]) for seg in ("segment-00", "segment-01")
              for r in _rows(tmp_path / "sb3_log" / seg / "progress.csv") if r.get("train/learning_rate")]
    # one PPO update per 128-step rollout, after it, at progress remaining 1 - t / 512; SB3 logs some of them
    expected = {t: 3e-4 + (t / 512) * (3e-5 - 3e-4) for t in (128, 256, 384, 512)}
    assert len(logged) >= 2 and all(any(v == pytest.approx(e, rel=1e-6) for e in expected.values()) for v in logged)
    assert logged == sorted(logged, reverse=True)
    from stable_baselines3 import PPO

    final = PPO.load(tmp_path / "model.zip", device="cpu")
    assert final.policy.optimizer.param_groups[0]["lr"] == pytest.approx(expected[512], rel=1e-6)


def test_a_folder_written_before_a_setting_existed_resumes_with_its_default(tmp_path):
    config = _tiny(total_steps=256)
    train(config, tmp_path, stop_at_step=128)
    saved = json.loads((tmp_path / "config.json").read_text())
    del saved["select_best"], saved["lr_final"]
    (tmp_path / "config.json").write_text(json.dumps(saved))
    assert train(config, tmp_path)["num_timesteps"] == 256
    with pytest.raises(ConfigMismatchError, match="select_best: False in the folder, True now"):
        train(_tiny(total_steps=256, select_best=True), tmp_path)


def test_train_builds_its_envs_with_the_given_vec_env_factory(tmp_path):
    from crowdnav_env.vector import make_sb3_vec_env

    calls = []

    def factory(config, seed):
        calls.append((config.n_envs, seed))
        return make_sb3_vec_env(config.env_id, config.n_envs, vec_env_cls="dummy", seed=seed, **config.env_kwargs)

    config = _tiny(total_steps=256)
    assert train(config, tmp_path, vec_env_factory=factory)["num_timesteps"] == 256
    assert len(calls) == 1 and calls[0][0] == 2
    assert int(_rows(tmp_path / "progress.csv")[-1]["episodes"]) >= 0


def test_a_batched_vec_env_run_resumes_from_its_checkpoint_and_writes_timing(tmp_path):
    config = _tiny(vec_env="batched", n_envs=4, total_steps=1024, checkpoint_every=256, log_every=256,
                   bc_episodes=2, bc_epochs=1, progress_reward=1.0, select_best=True)
    assert train(config, tmp_path, stop_at_step=512) is None
    assert json.loads((tmp_path / "checkpoint/state.json").read_text())["step"] == 512
    assert not (tmp_path / "timing.json").exists()
    result = train(config, tmp_path)
    assert [int(r["timesteps"]) for r in _rows(tmp_path / "progress.csv")] == [256, 512, 768, 1024]
    assert [int(r["timesteps"]) for r in _rows(tmp_path / "val.csv")] == [0, 256, 512, 768, 1024]
    assert (tmp_path / "sb3_log/segment-01/progress.csv").is_file() and result["summary"]["episodes"] == 3
    timing = json.loads((tmp_path / "timing.json").read_text())
    assert timing["vec_env"] == "batched" and timing["n_envs"] == 4 and timing["learn_steps"] == 1024
    assert timing["steps_per_s"] > 0 and timing["bc"]["episodes"] == 2 and timing["val_s"] > 0
