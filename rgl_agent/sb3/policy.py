"""A saved SB3 model as a policy of the benchmark: ``predict(obs, state, episode_start, deterministic)``.

SB3's zip format unpickles parts of the model: load only files from a source you trust.
"""

from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["ALGOS", "SB3Policy", "algo_class", "infer_algo", "load_sb3_policy"]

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

    def __init__(self, model: Any, algo: str) -> None:
        self.model, self.algo = model, algo
        self.observation_space, self.action_space = model.observation_space, model.action_space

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
        return self.model.predict(observation, state, episode_start, deterministic)


def load_sb3_policy(path: str | os.PathLike, algo: str | None = None, device: str = "cpu") -> SB3Policy:
    """Load the SB3 model zip at ``path`` (``algo`` inferred from the file when None)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such SB3 model file")
    algo = infer_algo(path) if algo is None else algo
    return SB3Policy(algo_class(algo).load(str(path), device=device), algo)
