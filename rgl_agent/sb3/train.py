"""Train an SB3 algorithm on a crowd-navigation env with this package's features extractors.

    crowdnav-train --algo ppo --extractor rgl --seed 0 --out runs/ppo-rgl-0 \\
        --total-steps 200000 --progress-reward 1.0 --bc-episodes 200 --n-envs 2

The run folder holds ``config.json`` (every setting and every hyperparameter given to SB3),
``progress.csv`` (the learning curve: env steps, wall time, steps/s, rolling episode return,
length and success rate of the last 100 training episodes), SB3's own logs under ``sb3_log/``
(CSV, and TensorBoard when ``tensorboard`` is installed; one folder per launch), ``bc.json``
(behaviour cloning, when asked for), ``checkpoint/`` (the model, the replay buffer of off-policy
algorithms, the step count), ``model.zip`` (final model) and ``eval.json`` (the final model,
deterministic, on the first ``--eval-episodes`` validation seeds, original reward).

With ``--select-best`` the model is also evaluated that way at every checkpoint and at the end:
``val.csv`` is that validation curve, ``best.zip`` the model of the best validation average return
(the criterion Algorithm 1 keeps ``best.safetensors`` by), and ``eval.json`` is then the best model's.

Re-running the same command on the same folder resumes from the last checkpoint (or only
evaluates, or does nothing, when those parts are done); a different configuration is refused.
Model zips are SB3's format, which unpickles: load them only from a source you trust.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

import crowdnav_env
from crowdnav_env.atomic import atomic_open, atomic_write

from ..cli_common import ArgumentParser, int_at_least, run, writable_dir
from .policy import algo_class

__all__ = ["ALGOS", "EXTRACTORS", "ConfigMismatchError", "SB3TrainConfig", "evaluate_model", "main", "train"]

ALGOS = ("ppo", "sac", "dqn")
EXTRACTORS = ("rgl", "attention", "mlp")
VEC_ENVS = ("subproc", "dummy", "batched")
ACTION_TYPES = ("discrete", "continuous")
_PROGRESS_FIELDS = ["timesteps", "wall_s", "steps_per_s", "episodes", "ep_rew_mean", "ep_len_mean", "success_rate"]
_VAL_FIELDS = ["timesteps", "success", "collision", "timeout", "extra_time", "avg_return", "best"]


class ConfigMismatchError(ValueError):
    """The run folder holds a run of another configuration."""


@dataclass(frozen=True)
class SB3TrainConfig:
    """Everything that defines a run. ``progress_reward`` 0 keeps the env's reward (no shaping);
    ``bc_episodes`` 0 skips the warm start. ``action_type`` None: continuous for SAC, discrete else.
    ``algo_kwargs`` override the defaults of :func:`algo_kwargs` (SB3 constructor keywords).
    ``lr_final`` None keeps the learning rate constant; a number decays it linearly from
    ``algo_kwargs``' learning_rate at step 0 to ``lr_final`` at ``total_steps``. ``select_best``:
    evaluate at every checkpoint and keep the best validation average return (module docstring)."""

    algo: str = "ppo"
    extractor: str = "rgl"
    seed: int = 0
    total_steps: int = 200_000
    progress_reward: float = 0.0
    bc_episodes: int = 0
    bc_epochs: int = 10
    bc_lr: float = 1e-3
    n_envs: int = 2
    vec_env: str = "subproc"
    env_id: str = "CrowdCircle-v0"
    action_type: str | None = None
    features_dim: int = 64
    checkpoint_every: int = 20_000
    log_every: int = 2_048
    eval_episodes: int = 100
    select_best: bool = False
    lr_final: float | None = None
    algo_kwargs: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        def choice(name: str, valid: tuple) -> None:
            if getattr(self, name) not in valid:
                raise ValueError(f"{name} must be one of {list(valid)}, got {getattr(self, name)!r}")

        def integer(name: str, lo: int) -> None:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise ValueError(f"{name} must be an integer >= {lo}, got {v!r}")

        choice("algo", ALGOS)
        choice("extractor", EXTRACTORS)
        choice("vec_env", VEC_ENVS)
        choice("env_id", tuple(crowdnav_env.ENV_IDS))
        if self.action_type is not None:
            choice("action_type", ACTION_TYPES)
        for name, lo in (("seed", 0), ("total_steps", 1), ("bc_episodes", 0), ("bc_epochs", 1), ("n_envs", 1),
                         ("features_dim", 8), ("checkpoint_every", 1), ("log_every", 1), ("eval_episodes", 1)):
            integer(name, lo)
        pr = self.progress_reward
        if isinstance(pr, bool) or not isinstance(pr, (int, float)) or not (math.isfinite(pr) and pr >= 0):
            raise ValueError(f"progress_reward must be a finite number >= 0 (0 = off), got {pr!r}")
        if not (isinstance(self.bc_lr, (int, float)) and self.bc_lr > 0):
            raise ValueError(f"bc_lr must be a number > 0, got {self.bc_lr!r}")
        if self.eval_episodes > len(crowdnav_env.benchmark_seeds("val")):
            raise ValueError(f"eval_episodes must be <= {len(crowdnav_env.benchmark_seeds('val'))}, "
                             f"got {self.eval_episodes}")
        if self.resolved_action_type == "discrete" and self.algo == "sac":
            raise ValueError("sac needs continuous actions; action_type='discrete' is invalid with algo='sac'")
        if self.resolved_action_type == "continuous" and self.algo == "dqn":
            raise ValueError("dqn needs discrete actions; action_type='continuous' is invalid with algo='dqn'")
        if not isinstance(self.algo_kwargs, dict):
            raise TypeError(f"algo_kwargs must be a dict, got {self.algo_kwargs!r}")
        if not isinstance(self.select_best, bool):
            raise ValueError(f"select_best must be True or False, got {self.select_best!r}")
        lr = self.lr_final
        if lr is not None and (isinstance(lr, bool) or not isinstance(lr, (int, float)) or not lr > 0):
            raise ValueError(f"lr_final must be a number > 0 or None (constant learning rate), got {lr!r}")

    @property
    def resolved_action_type(self) -> str:
        if self.action_type is not None:
            return self.action_type
        return "continuous" if self.algo == "sac" else "discrete"

    @property
    def env_kwargs(self) -> dict[str, Any]:
        return {"action_type": self.resolved_action_type}

    @property
    def gamma(self) -> float:
        """The learner's discount: the env's per-step gamma_step (0.974004 in the benchmark)."""
        return crowdnav_env.CrowdNavConfig.from_kwargs(**self.env_kwargs).gamma_step

    def to_dict(self) -> dict[str, Any]:
        """The settings plus what they resolve to (every hyperparameter the model is built with)."""
        return {
            **dataclasses.asdict(self),
            "resolved": {"action_type": self.resolved_action_type, "gamma": self.gamma,
                         "algo_kwargs": algo_kwargs(self)},
        }


def algo_kwargs(config: SB3TrainConfig) -> dict[str, Any]:
    """SB3 constructor keywords (besides policy, env, seed, device): the defaults of each
    algorithm here, then ``config.algo_kwargs``. ``gamma`` is always the env's gamma_step."""
    if config.algo == "ppo":
        base = {"learning_rate": 3e-4, "n_steps": 512, "batch_size": 256, "n_epochs": 10, "gae_lambda": 0.95,
                "clip_range": 0.2, "ent_coef": 0.01, "vf_coef": 0.5, "max_grad_norm": 0.5}
    elif config.algo == "sac":
        base = {"learning_rate": 3e-4, "buffer_size": 100_000, "learning_starts": 1_000, "batch_size": 256,
                "tau": 0.005, "train_freq": 1, "gradient_steps": 1, "ent_coef": "auto"}
    else:
        base = {"learning_rate": 1e-4, "buffer_size": 100_000, "learning_starts": 1_000, "batch_size": 64, "tau": 1.0,
                "train_freq": 4, "gradient_steps": 1, "target_update_interval": 1_000, "exploration_fraction": 0.3,
                "exploration_initial_eps": 1.0, "exploration_final_eps": 0.05}
    if "gamma" in config.algo_kwargs:
        raise ValueError("algo_kwargs must not set gamma: the learner's discount is the env's gamma_step")
    return {**base, **config.algo_kwargs, "gamma": config.gamma}


def learning_rate(config: SB3TrainConfig):
    """The ``learning_rate`` given to SB3: the constant of :func:`algo_kwargs`, or with ``lr_final``
    SB3's linear schedule of the training progress (SB3 counts it over the whole run, resumes included,
    since learn() is called with ``reset_num_timesteps=False``)."""
    from stable_baselines3.common.utils import LinearSchedule

    start = algo_kwargs(config)["learning_rate"]
    if config.lr_final is None:
        return start
    if not isinstance(start, (int, float)):
        raise ValueError(f"lr_final needs a numeric learning_rate in algo_kwargs, got {start!r}")
    return LinearSchedule(float(start), float(config.lr_final), end_fraction=1.0)


def policy_kwargs(config: SB3TrainConfig) -> dict[str, Any]:
    from .extractors import AttentionExtractor, RelationalGraphExtractor

    if config.extractor == "mlp":
        return {}
    cls = RelationalGraphExtractor if config.extractor == "rgl" else AttentionExtractor
    return {"features_extractor_class": cls, "features_extractor_kwargs": {"features_dim": config.features_dim}}


def derived_seed(*keys: int) -> int:
    """A seed in the training range (disjoint from the val and test seeds) from integer keys."""
    return int(np.random.default_rng(list(keys)).integers(*crowdnav_env.TRAIN_SEED_RANGE))


def _make_single_env(config: SB3TrainConfig, shaped: bool):
    import gymnasium as gym

    from .shaping import ProgressRewardWrapper

    env = gym.make(config.env_id, **config.env_kwargs)
    if shaped and config.progress_reward > 0:
        env = ProgressRewardWrapper(env, config.progress_reward, config.gamma)
    return env


def make_vec(config: SB3TrainConfig, seed: int):
    """The training VecEnv: ``make_vec_env`` (Monitor inside the shaping wrapper, so the logged
    episode returns are the env's own reward)."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    from crowdnav_env.vector import make_sb3_vec_env

    from .shaping import ProgressRewardVecWrapper, ProgressRewardWrapper

    if config.vec_env == "batched":  # one process, all crowds stepped together; shaping on the VecEnv
        venv = make_sb3_vec_env(config.env_id, config.n_envs, vec_env_cls="batched", seed=seed, **config.env_kwargs)
        if config.progress_reward > 0:
            venv = ProgressRewardVecWrapper(venv, config.progress_reward, config.gamma)
        return venv
    wrapper: dict[str, Any] = {}
    if config.progress_reward > 0:
        wrapper = {"wrapper_class": ProgressRewardWrapper,
                   "wrapper_kwargs": {"scale": config.progress_reward, "gamma": config.gamma}}
    vec_cls = SubprocVecEnv if config.vec_env == "subproc" and config.n_envs > 1 else DummyVecEnv
    return make_vec_env(config.env_id, n_envs=config.n_envs, seed=seed, env_kwargs=config.env_kwargs,
                        vec_env_cls=vec_cls, **wrapper)


# ---------------------------------------------------------------------- run folder
class _ProgressLog:
    """progress.csv, appended row by row; on resume, rows past the checkpoint are dropped."""

    def __init__(self, path: Path, keep_upto: int | None) -> None:
        self.path = path
        if keep_upto is None or not path.exists():
            atomic_write(path, ",".join(_PROGRESS_FIELDS) + "\n")
            return
        with open(path, newline="") as f:
            rows = [r for r in csv.DictReader(f) if None not in r.values() and r["timesteps"].isdigit()
                    and int(r["timesteps"]) <= keep_upto]
        with atomic_open(path, "w", newline="") as f:
            w = csv.DictWriter(f, _PROGRESS_FIELDS)
            w.writeheader()
            w.writerows(rows)

    def write(self, row: dict[str, Any]) -> None:
        with open(self.path, "a", newline="") as f:
            csv.DictWriter(f, _PROGRESS_FIELDS).writerow({k: f"{v:.6g}" if isinstance(v, float) else v
                                                          for k, v in row.items()})


def _read_json(path: Path) -> Any:
    with open(path) as f:
        return json.load(f)


def _check_config(out: Path, config: SB3TrainConfig) -> bool:
    """True if the folder already holds this run's config.json; raise if it holds another one."""
    path = out / "config.json"
    if not path.exists():
        return False
    saved = _read_json(path)
    ours = json.loads(json.dumps(config.to_dict()))
    # a setting added after the folder was written reads as its default there
    defaults = json.loads(json.dumps(dataclasses.asdict(SB3TrainConfig())))
    saved = {**{k: defaults[k] for k in set(ours) - set(saved) if k in defaults}, **saved}
    if saved != ours:
        keys = sorted(k for k in set(saved) | set(ours) if saved.get(k) != ours.get(k))
        diff = ", ".join(f"{k}: {saved.get(k)!r} in the folder, {ours.get(k)!r} now" for k in keys)
        raise ConfigMismatchError(f"{out} holds a run with another configuration ({diff}); use a new --out folder")
    return True


def _callback(config: SB3TrainConfig, out: Path, log: _ProgressLog, state: dict[str, Any], stop_at_step: int | None):
    from stable_baselines3.common.callbacks import BaseCallback

    class RunCallback(BaseCallback):
        """Checkpoints at the start of a rollout (after the last update, before new data), with a
        validation evaluation first when ``select_best``, and writes a progress row every
        ``log_every`` env steps. Evaluation time is kept out of ``learn_s`` (it is ``val_s``)."""

        def _on_training_start(self) -> None:
            self.stop = False
            self.t0, self.steps0 = time.perf_counter(), self.num_timesteps
            self.next_log = (self.num_timesteps // config.log_every + 1) * config.log_every
            self.next_ckpt = (self.num_timesteps // config.checkpoint_every + 1) * config.checkpoint_every

        def _on_rollout_start(self) -> None:
            if self.num_timesteps >= self.next_ckpt:
                self.next_ckpt = (self.num_timesteps // config.checkpoint_every + 1) * config.checkpoint_every
                state["learn_s"] += time.perf_counter() - self.t0
                state["learn_steps"] += self.num_timesteps - self.steps0
                if config.select_best:
                    validate(self.model, config, out, state)
                self.t0, self.steps0 = time.perf_counter(), self.num_timesteps
                save_checkpoint(self.model, out, state)
                self.stop = stop_at_step is not None and self.num_timesteps >= stop_at_step

        def _on_step(self) -> bool:
            if self.stop:
                return False
            state["episodes"] += int(np.sum(self.locals["dones"]))
            if self.num_timesteps >= self.next_log:
                self.next_log += config.log_every
                m = self.model
                rews = [e["r"] for e in m.ep_info_buffer]
                lens = [e["l"] for e in m.ep_info_buffer]
                elapsed = time.perf_counter() - self.t0
                log.write({
                    "timesteps": self.num_timesteps,
                    "wall_s": state["learn_s"] + elapsed,
                    "steps_per_s": (self.num_timesteps - self.steps0) / max(elapsed, 1e-9),
                    "episodes": state["episodes"],
                    "ep_rew_mean": float(np.mean(rews)) if rews else "",
                    "ep_len_mean": float(np.mean(lens)) if lens else "",
                    "success_rate": float(np.mean(m.ep_success_buffer)) if m.ep_success_buffer else "",
                })
            return True

        def finish(self) -> None:
            state["learn_s"] += time.perf_counter() - self.t0
            state["learn_steps"] += self.num_timesteps - self.steps0

    return RunCallback()


def validate(model: Any, config: SB3TrainConfig, out: Path, state: dict[str, Any]) -> None:
    """Evaluate ``model`` on the first ``eval_episodes`` val seeds (once per step count), add the row
    to ``state["val"]`` and rewrite val.csv; a new best average return goes to
    checkpoint/best-<step>.zip, named by ``state["best_file"]`` once the next state.json is written
    (so a kill before that leaves the previous best in force)."""
    step = int(model.num_timesteps)
    if any(r["timesteps"] == step for r in state["val"]):
        return
    t0 = time.perf_counter()
    s = evaluate_model(model, config, crowdnav_env.benchmark_seeds("val")[: config.eval_episodes])["summary"]
    best = s["avg_return"] > max((r["avg_return"] for r in state["val"]), default=-math.inf)
    state["val"].append({"timesteps": step, **{k: float(s[k]) for k in _VAL_FIELDS[1:-1]}, "best": best})
    if best:
        (out / "checkpoint").mkdir(parents=True, exist_ok=True)
        with atomic_open(out / "checkpoint" / f"best-{step}.zip", "wb") as f:
            model.save(f)
        state["best_file"] = f"best-{step}.zip"
    with atomic_open(out / "val.csv", "w", newline="") as f:
        w = csv.DictWriter(f, _VAL_FIELDS)
        w.writeheader()
        w.writerows({k: f"{v:.6g}" if isinstance(v, float) else int(v) for k, v in r.items()} for r in state["val"])
    state["val_s"] = state.get("val_s", 0.0) + time.perf_counter() - t0


def save_checkpoint(model: Any, out: Path, state: dict[str, Any]) -> None:
    """checkpoint/model-<step>.zip (+ replay-<step>.pkl), then state.json naming them (and the best
    model so far, ``best_file``), then the older files are removed: a kill at any point leaves a
    consistent checkpoint."""
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

    ck = out / "checkpoint"
    ck.mkdir(parents=True, exist_ok=True)
    step = int(model.num_timesteps)
    with atomic_open(ck / f"model-{step}.zip", "wb") as f:
        model.save(f)
    files = [f"model-{step}.zip"]
    if isinstance(model, OffPolicyAlgorithm):
        with atomic_open(ck / f"replay-{step}.pkl", "wb") as f:
            model.save_replay_buffer(f)
        files.append(f"replay-{step}.pkl")
    state.update(step=step, files=files)
    atomic_write(ck / "state.json", json.dumps(state, indent=2))
    for p in ck.iterdir():
        if p.name not in files and p.name != state.get("best_file") and p.suffix in (".zip", ".pkl"):
            p.unlink()


def _logger(out: Path, segment: int):
    from stable_baselines3.common.logger import configure

    formats = ["csv"]
    try:
        import tensorboard  # noqa: F401

        formats.append("tensorboard")
    except ImportError:
        print("rgl_agent.sb3.train: tensorboard is not installed; SB3 logs as CSV only (pip install tensorboard)")
    return configure(str(out / "sb3_log" / f"segment-{segment:02d}"), formats)


def train(config: SB3TrainConfig, out: str | Path, stop_at_step: int | None = None,
          vec_env_factory: Callable[[SB3TrainConfig, int], Any] = make_vec) -> dict[str, Any] | None:
    """Run (or resume, or finish) the run of ``config`` in ``out``; returns eval.json's content.

    stop_at_step: leave after the first checkpoint at or past this many env steps, as a killed
    run would (returns None; the same call without it resumes). vec_env_factory(config, seed): the
    training VecEnv (default :func:`make_vec`; any SB3 VecEnv whose episodes report Monitor's
    ``info["episode"]`` and the env's unshaped reward there). Raises ConfigMismatchError when
    ``out`` holds another configuration's run."""
    import torch
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

    torch.set_num_threads(1)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if not _check_config(out, config):
        atomic_write(out / "config.json", json.dumps(config.to_dict(), indent=2))
    if (out / "eval.json").exists() and (out / "model.zip").exists():
        return _read_json(out / "eval.json")
    cls = algo_class(config.algo)
    if not (out / "model.zip").exists():
        ck = out / "checkpoint"
        state = _read_json(ck / "state.json") if (ck / "state.json").exists() else None
        segment = len(list((out / "sb3_log").glob("segment-*"))) if (out / "sb3_log").exists() else 0
        env = vec_env_factory(config, derived_seed(config.seed, 0 if state is None else state["step"], segment))
        if state is None:
            model = cls("MultiInputPolicy", env, seed=config.seed, device="cpu", verbose=0,
                        policy_kwargs=policy_kwargs(config),
                        **{**algo_kwargs(config), "learning_rate": learning_rate(config)})
            state = {"step": 0, "files": [], "learn_s": 0.0, "learn_steps": 0, "episodes": 0, "bc": None,
                     "val": [], "best_file": None, "val_s": 0.0}
            if config.bc_episodes > 0:
                state["bc"] = _behaviour_cloning(model, config, out)
            if config.select_best:
                validate(model, config, out, state)
            save_checkpoint(model, out, state)
        else:
            model = cls.load(str(ck / state["files"][0]), env=env, device="cpu")
            if isinstance(model, OffPolicyAlgorithm):
                model.load_replay_buffer(str(ck / state["files"][1]))
        if stop_at_step is not None and model.num_timesteps >= stop_at_step:
            env.close()
            return None
        log = _ProgressLog(out / "progress.csv", None if state["step"] == 0 and segment == 0 else state["step"])
        model.set_logger(_logger(out, segment))
        callback = _callback(config, out, log, state, stop_at_step)
        remaining = config.total_steps - int(model.num_timesteps)
        if remaining > 0:
            model.learn(total_timesteps=remaining, callback=callback, reset_num_timesteps=False, progress_bar=False)
            callback.finish()
        env.close()
        if model.num_timesteps < config.total_steps:
            return None
        if config.select_best:
            validate(model, config, out, state)
            save_checkpoint(model, out, state)  # names the final best model before it is copied out
            atomic_write(out / "best.zip", (out / "checkpoint" / state["best_file"]).read_bytes())
        state["step"] = int(model.num_timesteps)
        atomic_write(out / "timing.json", json.dumps({
            "learn_s": state["learn_s"], "learn_steps": state["learn_steps"],
            "steps_per_s": state["learn_steps"] / max(state["learn_s"], 1e-9), "n_envs": config.n_envs,
            "vec_env": config.vec_env, "bc": state["bc"], "val_s": state.get("val_s", 0.0),
        }, indent=2))
        with atomic_open(out / "model.zip", "wb") as f:
            model.save(f)
    else:
        model = None
    if config.select_best or model is None:  # the model eval.json is about, from its file
        model = cls.load(str(out / ("best.zip" if config.select_best else "model.zip")), device="cpu")
    result = evaluate_model(model, config, crowdnav_env.benchmark_seeds("val")[: config.eval_episodes])
    result["num_timesteps"] = int(model.num_timesteps)
    atomic_write(out / "eval.json", json.dumps(result, indent=2))
    return result


def _behaviour_cloning(model: Any, config: SB3TrainConfig, out: Path) -> dict[str, Any]:
    from .bc import collect_demonstrations, pretrain

    t0 = time.perf_counter()
    demos = collect_demonstrations(lambda: _make_single_env(config, shaped=True), config.bc_episodes,
                                   derived_seed(config.seed, 1), config.gamma)
    t1 = time.perf_counter()
    losses = pretrain(model, demos, config.bc_epochs, lr=config.bc_lr, seed=config.seed)
    info = {"episodes": demos.episodes, "kept": demos.kept, "transitions": len(demos), "epoch_losses": losses,
            "collect_s": t1 - t0, "pretrain_s": time.perf_counter() - t1}
    atomic_write(out / "bc.json", json.dumps(info, indent=2))
    return {k: info[k] for k in ("episodes", "kept", "transitions", "collect_s", "pretrain_s")}


def evaluate_model(model: Any, config: SB3TrainConfig, seeds: list[int]) -> dict[str, Any]:
    """Deterministic episodes of ``model`` on ``seeds`` with the env's own reward (no shaping), by
    the project's one evaluation function (:func:`rgl_agent.evaluation.evaluate`); the Table 1 metrics."""
    from ..evaluation import evaluate
    from .policy import SB3Policy

    env = {**crowdnav_env.ENV_IDS[config.env_id], **config.env_kwargs}
    result = evaluate(SB3Policy(model, config.algo), seeds, env)
    return {"split": "val", "seeds": [int(s) for s in seeds], "summary": result.summary,
            "events": [r["event"] for r in result.records]}


def _json_object(text: str) -> dict[str, Any]:
    try:
        value = json.loads(text)
    except json.JSONDecodeError as e:
        raise argparse.ArgumentTypeError(f"not valid JSON ({e}): {text!r}") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"expected a JSON object of SB3 keywords, got {text!r}")
    return value


def build_parser() -> ArgumentParser:
    d = SB3TrainConfig
    ap = ArgumentParser(prog="crowdnav-train", description=__doc__.split("\n\n")[0])
    ap.add_argument("--algo", choices=ALGOS, required=True, help="the Stable-Baselines3 algorithm")
    ap.add_argument("--extractor", choices=EXTRACTORS, default="rgl",
                    help="features extractor: relational graph, SARL-style attention, or SB3's default MLP")
    ap.add_argument("--seed", type=int_at_least(0), default=0, help="run seed (SB3, envs, demonstrations)")
    ap.add_argument("--out", type=Path, required=True, help="run folder (created; resumed if it holds the same run)")
    ap.add_argument("--total-steps", type=int_at_least(1), default=d.total_steps, help="env steps to train for")
    ap.add_argument("--progress-reward", type=float, default=0.0,
                    help="potential-based progress shaping, reward per metre of progress; 0 = off (the paper's reward)")
    ap.add_argument("--bc-episodes", type=int_at_least(0), default=0,
                    help="ORCA demonstration episodes for a behaviour-cloning warm start; 0 = none")
    ap.add_argument("--bc-epochs", type=int_at_least(1), default=d.bc_epochs, help="behaviour-cloning epochs")
    ap.add_argument("--n-envs", type=int_at_least(1), default=d.n_envs, help="parallel envs")
    ap.add_argument("--vec-env", choices=VEC_ENVS, default=d.vec_env, help="SB3 vector env class")
    ap.add_argument("--env-id", choices=tuple(crowdnav_env.ENV_IDS), default=d.env_id, help="registered env id")
    ap.add_argument("--action-type", choices=ACTION_TYPES, default=None,
                    help="env action type (default: continuous for SAC, discrete for PPO and DQN)")
    ap.add_argument("--checkpoint-every", type=int_at_least(1), default=d.checkpoint_every,
                    help="env steps between resumable checkpoints")
    ap.add_argument("--log-every", type=int_at_least(1), default=d.log_every, help="env steps between progress rows")
    ap.add_argument("--eval-episodes", type=int_at_least(1), default=d.eval_episodes,
                    help="validation seeds the final model is evaluated on")
    ap.add_argument("--select-best", action="store_true",
                    help="evaluate at every checkpoint too; eval.json and best.zip: the best validation avg. return")
    ap.add_argument("--lr-final", type=float, default=None,
                    help="decay the learning rate linearly to this value at --total-steps (default: constant)")
    ap.add_argument("--algo-kwargs", type=_json_object, default={},
                    help='JSON object of SB3 keywords, e.g. \'{"n_steps": 256}\'')
    return ap


def _body(argv: list[str] | None) -> int:
    args = build_parser().parse_args(argv)
    config = SB3TrainConfig(
        algo=args.algo, extractor=args.extractor, seed=args.seed, total_steps=args.total_steps,
        progress_reward=args.progress_reward, bc_episodes=args.bc_episodes, bc_epochs=args.bc_epochs,
        n_envs=args.n_envs, vec_env=args.vec_env, env_id=args.env_id, action_type=args.action_type,
        checkpoint_every=args.checkpoint_every, log_every=args.log_every, eval_episodes=args.eval_episodes,
        select_best=args.select_best, lr_final=args.lr_final, algo_kwargs=args.algo_kwargs,
    )
    result = train(config, writable_dir(args.out))
    s = result["summary"]
    print(f"{args.out}: val success {s['success']:.3f} collision {s['collision']:.3f} timeout {s['timeout']:.3f} "
          f"extra time {s['extra_time']:.2f} s avg return {s['avg_return']:.3f} over {s['episodes']} episodes")
    return 0


def main(argv: list[str] | None = None) -> int:
    """``crowdnav-train --algo ...`` (also ``python -m rgl_agent.sb3.train``)."""
    return run("crowdnav-train", _body, argv)


if __name__ == "__main__":
    raise SystemExit(main())
