"""Checkpoints shipped with the package and :func:`load_pretrained`.

Files: ``<name>-seed<k>.safetensors`` (the agent's policy format, loadable by
:func:`rgl_agent.load_policy`) and ``<name>-seed<k>.json`` (how it was trained: the full
TrainConfig, the schedule actually run, wall time, validation and test metrics).
"""

from __future__ import annotations

import json
import numbers
import re
from importlib import resources
from pathlib import Path
from typing import Any

__all__ = ["load_pretrained", "available", "PRETRAINED_NAMES", "SB3_NAMES", "pretrained_dir", "metadata"]

#: Every name :func:`load_pretrained` knows; ``mp-rgl-rc`` ships no checkpoint yet (loading it
#: raises FileNotFoundError until one is added).
PRETRAINED_NAMES = ("orca", "lm-sarl-linear", "rgl-linear", "mp-rgl-onestep", "mp-rgl-multistep", "mp-rgl-rc",
                    "ppo-rgl")
#: Shipped names trained with Stable-Baselines3 (``crowdnav-train --algo``), loaded as SB3 policies.
SB3_NAMES = ("ppo-rgl",)
_FILE = re.compile(r"^(?P<name>[a-z\-]+)-seed(?P<seed>\d+)\.safetensors$")


def pretrained_dir() -> Path:
    return Path(str(resources.files(__name__)))


def available() -> dict[str, list[int]]:
    """Shipped checkpoints: {name: [seeds]} (``orca`` needs none and is always available)."""
    out: dict[str, list[int]] = {n: [] for n in PRETRAINED_NAMES if n != "orca"}
    for p in pretrained_dir().iterdir():
        m = _FILE.match(p.name)
        if m and m["name"] in out:
            out[m["name"]].append(int(m["seed"]))
    return {k: sorted(v) for k, v in out.items()}


def _resolve(name: str, seed: int | None) -> Path:
    if name not in PRETRAINED_NAMES:
        raise ValueError(f"unknown pretrained policy {name!r}; valid names are {list(PRETRAINED_NAMES)}")
    seeds = available()[name]
    if seed is None:
        if not seeds:
            raise FileNotFoundError(f"no pretrained checkpoint for {name!r} is shipped in {pretrained_dir()}")
        seed = seeds[0]
    path = pretrained_dir() / f"{name}-seed{seed}.safetensors"
    if not path.is_file():
        raise FileNotFoundError(f"no pretrained checkpoint for {name!r} with seed {seed}; shipped seeds: {seeds}")
    return path


def metadata(name: str, seed: int | None = None) -> dict[str, Any]:
    """The JSON record of how a shipped checkpoint was trained and what it scored."""
    if name == "orca":
        return {"method": "orca", "safety_margin": 0.0, "trained": False}
    path = _resolve(name, seed).with_suffix(".json")
    return json.loads(path.read_text()) if path.is_file() else {}


def load_pretrained(name: str, seed: int | None = None, device: str = "cpu", observation_space=None):
    """A ready policy: ``orca`` (no weights; safety margin 0, the paper's ORCA row; a continuous
    controller, acting in ``action_type="continuous"`` envs with the normalised command
    velocity / v_pref) or one of the learned methods
    ``lm-sarl-linear``, ``rgl-linear``, ``mp-rgl-onestep``, ``mp-rgl-multistep``, ``mp-rgl-rc`` from the
    shipped checkpoints (``seed``: the training seed; None = the lowest shipped). The learned
    policies act in ``Discrete(81)`` envs (``CrowdCircle-v0``) with the planning (d, w) they
    were trained with. ``observation_space``: the Dict space of the env the policy will act in,
    when its crowd size differs from the benchmark's 5 humans (the networks take any number of
    humans; e.g. the PettingZoo env's, which adds the other robots). Unknown name, a seed that
    is not an int, or a seed for ``orca`` -> ValueError; checkpoint not shipped -> FileNotFoundError.
    """
    if seed is not None:
        if isinstance(seed, bool) or not isinstance(seed, numbers.Integral):
            raise ValueError(f"seed must be an int (a training seed) or None, got {seed!r}")
        seed = int(seed)
    if name == "orca":
        if seed is not None:
            raise ValueError(f"orca has no training seeds (it has no weights); got seed={seed!r}, pass none")
        from crowdnav_env import CrowdNavConfig
        from crowdnav_env.gym_env import make_action_space
        from crowdnav_env.observation import observation_slots
        from crowdnav_env.observation import observation_space as make_observation_space

        from ..policies import ORCAPolicy

        cfg = CrowdNavConfig(action_type="continuous")
        space = observation_space or make_observation_space(cfg, observation_slots(cfg.human_num, 1))
        return ORCAPolicy(space, make_action_space(cfg), config=cfg, safety_margin=0.0).to(device)
    if name in SB3_NAMES:
        from ..sb3.policy import load_sb3_weights

        return load_sb3_weights(_resolve(name, seed), method=name, device=device, observation_space=observation_space)
    from ..policies import load_policy

    return load_policy(_resolve(name, seed), device=device, observation_space=observation_space)
