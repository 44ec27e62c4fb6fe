"""A saved SB3 model as a policy of the benchmark: ``predict(obs, state, episode_start, deterministic)``.

SB3's zip format unpickles parts of the model: load only files from a source you trust.
"""

from __future__ import annotations

import dataclasses
import json
import os
import warnings
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["ALGOS", "SB3Policy", "algo_class", "infer_algo", "load_sb3_policy", "save_sb3_weights", "load_sb3_weights"]

#: The safetensors metadata key holding the run's SB3TrainConfig (as JSON).
_CONFIG_KEY = "rgl_agent.sb3.config"
#: ... and the names of tensors stored once under another name (shared modules).
_ALIAS_KEY = "rgl_agent.sb3.aliases"

ALGOS = ("ppo", "a2c", "sac", "td3", "dqn")


def algo_class(name: str):
    """The SB3 algorithm class of ``name`` (one of :data:`ALGOS`)."""
    import stable_baselines3 as sb3

    if name not in ALGOS:
        raise ValueError(f"algo must be one of {list(ALGOS)}, got {name!r}")
    return getattr(sb3, name.upper())


def infer_algo(path: str | os.PathLike) -> str:
    """The algorithm that saved the SB3 zip at ``path``, read from its JSON ``data`` entry
    (the module of its policy class; PPO and A2C share one, PPO alone stores ``n_epochs``)."""
    try:
        with zipfile.ZipFile(path) as z:
            data = json.loads(z.read("data"))
        module = data["policy_class"]["__module__"]
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as e:
        raise ValueError(f"{path}: not a Stable-Baselines3 model zip ({e})") from e
    for name in ("dqn", "sac", "td3"):
        if module == f"stable_baselines3.{name}.policies":
            return name
    if module == "stable_baselines3.common.policies":
        return "ppo" if "n_epochs" in data else "a2c"
    raise ValueError(f"{path}: policy class from {module!r}, not one of SB3's {list(ALGOS)}")


class SB3Policy:
    """A trained SB3 model behind the ``predict`` contract of the benchmark's policies.

    ``predict`` takes one observation dict or a batch (leading n_envs axis) and returns
    (actions, state) exactly as the model's own ``predict``; ``deterministic`` defaults to True
    (evaluation). ``observation_space`` / ``action_space`` are the model's."""

    def __init__(self, model: Any, algo: str, method: str | None = None) -> None:
        self.model, self.algo = model, algo
        self.method = method or f"{algo}-sb3"
        self.observation_space, self.action_space = model.observation_space, model.action_space

    def set_training_mode(self, mode: bool) -> None:
        self.model.policy.set_training_mode(mode)

    def predict(
        self,
        observation: dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        if not isinstance(observation, dict):
            raise TypeError(
                f"observation must be the env's Dict observation, got {type(observation).__name__}"
                + (" (did you pass the (obs, info) tuple of env.reset()?)" if isinstance(observation, tuple) else "")
            )
        missing = set(self.observation_space.spaces) - set(observation)
        if missing:
            raise ValueError(f"observation lacks keys {sorted(missing)} that the model was trained with")
        # a world may add keys (static obstacles) that a model trained without them does not read
        observation = {k: observation[k] for k in self.observation_space.spaces}
        return self.model.predict(observation, state, episode_start, deterministic)


def load_sb3_policy(path: str | os.PathLike, algo: str | None = None, device: str = "cpu") -> SB3Policy:
    """Load the SB3 model zip at ``path`` (``algo`` inferred from the file when None)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such SB3 model file")
    algo = infer_algo(path) if algo is None else algo
    return SB3Policy(algo_class(algo).load(str(path), device=device), algo)


def save_sb3_weights(model: Any, config: Any, path: str | os.PathLike) -> None:
    """The model's policy weights as safetensors with its ``SB3TrainConfig`` in the metadata: a
    file that loads without unpickling anything (:func:`load_sb3_weights`)."""
    from safetensors.torch import save

    from crowdnav_env.atomic import atomic_write

    tensors: dict[str, Any] = {}
    aliases: dict[str, str] = {}  # SB3 shares one features extractor between actor and critic
    first_of: dict[int, str] = {}
    for k, v in model.policy.state_dict().items():
        ptr = v.data_ptr()
        if ptr in first_of:
            aliases[k] = first_of[ptr]
        else:
            first_of[ptr] = k
            tensors[k] = v.detach().cpu().contiguous()
    meta = {_CONFIG_KEY: json.dumps(dataclasses.asdict(config), sort_keys=True), _ALIAS_KEY: json.dumps(aliases)}
    atomic_write(path, save(tensors, metadata=meta))


def load_sb3_weights(path: str | os.PathLike, method: str | None = None, device: str = "cpu",
                     observation_space: Any = None) -> SB3Policy:
    """An :class:`SB3Policy` rebuilt from a :func:`save_sb3_weights` file: the model is constructed
    from the saved configuration (the same extractor, spaces and SB3 keywords as in training) and
    the weights are loaded into it; nothing is unpickled. ``observation_space``: the Dict space of
    the env it will act in, when its crowd size differs (the graph extractor takes any number of
    humans)."""
    import gymnasium as gym

    from ..policies import read_safetensors
    from .train import SB3TrainConfig, algo_kwargs, policy_kwargs

    path = Path(path)
    meta, tensors = read_safetensors(path, "SB3 weights file")
    if _CONFIG_KEY not in meta:
        raise ValueError(f"{path}: not an SB3 weights file of rgl_agent (no {_CONFIG_KEY!r} metadata)")
    config = SB3TrainConfig(**json.loads(meta[_CONFIG_KEY]))
    changes = {} if observation_space is None else {"human_num": int(observation_space["humans"].shape[0])}
    env = gym.make(config.env_id, **config.env_kwargs, **changes)
    with warnings.catch_warnings():
        # the model only acts here: PPO's remark that its training batch does not divide one env's
        # rollout (n_steps * 1 env) concerns training, which this model never does
        warnings.filterwarnings("ignore", message="You have specified a mini-batch size", category=UserWarning)
        model = algo_class(config.algo)("MultiInputPolicy", env, policy_kwargs=policy_kwargs(config),
                                        device=device, **algo_kwargs(config))
    aliases = json.loads(meta.get(_ALIAS_KEY, "{}"))
    model.policy.load_state_dict({**tensors, **{k: tensors[v] for k, v in aliases.items()}})
    env.close()
    return SB3Policy(model, config.algo, method=method)
