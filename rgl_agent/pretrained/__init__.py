"""Checkpoints shipped with the package and :func:`load_pretrained`.

Files: ``<name>-seed<k>.safetensors`` (the agent's policy format, loadable by
:func:`rgl_agent.load_policy`) and ``<name>-seed<k>.json`` (how it was trained: the full
TrainConfig, the schedule actually run, wall time, validation and test metrics).

A *variant* says what a checkpoint was trained on (:data:`VARIANTS`): ``specialist`` (the
paper's setting, CrowdCircle-v0 with 5 humans; files ``<name>-seed<k>.*``), ``generalist`` (a
mix of worlds, ``benchmarks/experiments/generalist``; files ``<name>-generalist-seed<k>.*``) and
``unicycle-generalist`` (the same mix with a unicycle robot, the original code's rotation
constraint; files ``<name>-unicycle-generalist-seed<k>.*``).
"""

from __future__ import annotations

import json
import numbers
from importlib import resources
from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping

__all__ = ["load_pretrained", "available", "available_variants", "PRETRAINED_NAMES", "SB3_NAMES", "VARIANTS",
           "DEFAULT_VARIANT", "VARIANT_ENV", "pretrained_dir", "metadata", "checkpoint_stem", "parse_checkpoint_name",
           "check_variant", "checkpoint_path"]

#: Every name :func:`load_pretrained` knows (``mp-rgl-rc``: the robot-centric MP-RGL-Multistep).
PRETRAINED_NAMES = ("orca", "lm-sarl-linear", "rgl-linear", "mp-rgl-onestep", "mp-rgl-multistep", "mp-rgl-rc",
                    "ppo-rgl")
#: Shipped names trained with Stable-Baselines3 (``crowdnav-train --algo``), loaded as SB3 policies.
SB3_NAMES = ("ppo-rgl",)
#: What a checkpoint was trained on (see the module docstring); the first is the default.
VARIANTS = ("specialist", "generalist", "unicycle-generalist")
DEFAULT_VARIANT = VARIANTS[0]
#: The env settings a variant's policies act in on top of any world's: the robot they were trained
#: to steer (a unicycle policy in a holonomic env would read its heading feature wrongly).
VARIANT_ENV: Mapping[str, Mapping[str, Any]] = MappingProxyType({
    "specialist": MappingProxyType({}),
    "generalist": MappingProxyType({}),
    "unicycle-generalist": MappingProxyType({"kinematics": "unicycle"}),
})
_SUFFIX = ".safetensors"


def pretrained_dir() -> Path:
    return Path(str(resources.files(__name__)))


def check_variant(variant: Any) -> str:
    """``variant`` if it is one of :data:`VARIANTS`, else ValueError naming the valid ones."""
    if variant not in VARIANTS:
        raise ValueError(f"unknown checkpoint variant {variant!r}; valid variants are {list(VARIANTS)}")
    return variant


def checkpoint_stem(name: str, seed: int, variant: str = DEFAULT_VARIANT) -> str:
    """The file name without suffix of a shipped checkpoint: ``<name>-seed<k>`` for the default
    variant (the names the specialists always had), ``<name>-<variant>-seed<k>`` for the others."""
    check_variant(variant)
    return f"{name}-seed{seed}" if variant == DEFAULT_VARIANT else f"{name}-{variant}-seed{seed}"


def parse_checkpoint_name(file_name: str) -> tuple[str, str, int] | None:
    """(name, variant, seed) of a shipped checkpoint's file name (``.safetensors``), or None when
    it names no known method and variant (names and variants hold hyphens, so they are matched
    whole rather than split)."""
    if not file_name.endswith(_SUFFIX):
        return None
    stem, sep, seed = file_name[: -len(_SUFFIX)].rpartition("-seed")
    if not sep or not seed.isdigit():
        return None
    for name in PRETRAINED_NAMES:
        for variant in VARIANTS:
            if checkpoint_stem(name, 0, variant)[: -len("-seed0")] == stem:
                return name, variant, int(seed)
    return None


def available_variants() -> dict[str, dict[str, list[int]]]:
    """Shipped checkpoints of every variant: {variant: {name: [seeds]}}, every variant and every
    learned name present (an empty list when none is shipped)."""
    out: dict[str, dict[str, list[int]]] = {v: {n: [] for n in PRETRAINED_NAMES if n != "orca"} for v in VARIANTS}
    for p in pretrained_dir().iterdir():
        parsed = parse_checkpoint_name(p.name)
        if parsed and parsed[0] != "orca":
            name, variant, seed = parsed
            out[variant][name].append(seed)
    return {v: {n: sorted(s) for n, s in by_name.items()} for v, by_name in out.items()}


def available(variant: str = DEFAULT_VARIANT) -> dict[str, list[int]]:
    """Shipped checkpoints of one variant (default: the specialists): {name: [seeds]} (``orca``
    needs none and is always available)."""
    return available_variants()[check_variant(variant)]


def _resolve(name: str, seed: int | None, variant: str) -> Path:
    if name not in PRETRAINED_NAMES:
        raise ValueError(f"unknown pretrained policy {name!r}; valid names are {list(PRETRAINED_NAMES)}")
    seeds = available(variant)[name]
    what = repr(name) if variant == DEFAULT_VARIANT else f"{name!r} (variant {variant!r})"
    if seed is None:
        if not seeds:
            raise FileNotFoundError(f"no pretrained checkpoint for {what} is shipped in {pretrained_dir()}")
        seed = seeds[0]
    path = pretrained_dir() / (checkpoint_stem(name, seed, variant) + _SUFFIX)
    if not path.is_file():
        raise FileNotFoundError(f"no pretrained checkpoint for {what} with seed {seed}; shipped seeds: {seeds}")
    return path


def checkpoint_path(name: str, seed: int | None = None, variant: str = DEFAULT_VARIANT) -> Path:
    """The shipped file :func:`load_pretrained` loads for a learned ``name`` (``seed`` None: the
    lowest shipped of ``variant``); unknown name -> ValueError, not shipped -> FileNotFoundError."""
    check_variant(variant)
    return _resolve(name, seed, variant)


def _check_orca_variant(variant: str) -> None:
    if variant != DEFAULT_VARIANT:
        raise ValueError(f"orca has no trained variants (it has no weights); got variant={variant!r}, "
                         f"pass {DEFAULT_VARIANT!r}")


def metadata(name: str, seed: int | None = None, variant: str = DEFAULT_VARIANT) -> dict[str, Any]:
    """The JSON record of how a shipped checkpoint was trained and what it scored."""
    check_variant(variant)
    if name == "orca":
        _check_orca_variant(variant)
        return {"method": "orca", "safety_margin": 0.0, "trained": False}
    path = _resolve(name, seed, variant).with_suffix(".json")
    return json.loads(path.read_text()) if path.is_file() else {}


def load_pretrained(name: str, seed: int | None = None, device: str = "cpu", observation_space=None,
                    variant: str = DEFAULT_VARIANT):
    """A ready policy: ``orca`` (no weights; safety margin 0, the paper's ORCA row; a continuous
    controller, acting in ``action_type="continuous"`` envs with the normalised command
    velocity / v_pref) or one of the learned methods
    ``lm-sarl-linear``, ``rgl-linear``, ``mp-rgl-onestep``, ``mp-rgl-multistep``, ``mp-rgl-rc`` from the
    shipped checkpoints (``seed``: the training seed; None = the lowest shipped of the variant).
    ``variant``: one of :data:`VARIANTS` (default the specialists); a policy of a variant acts in
    envs with :data:`VARIANT_ENV`'s settings (``unicycle-generalist``: ``kinematics="unicycle"``).
    The learned policies act in ``Discrete(81)`` envs (``CrowdCircle-v0``) with the planning (d, w) they
    were trained with. ``observation_space``: the Dict space of the env the policy will act in,
    when its crowd size differs from the benchmark's 5 humans (the networks take any number of
    humans; e.g. the PettingZoo env's, which adds the other robots). Unknown name or variant, a seed that
    is not an int, or a seed or variant for ``orca`` -> ValueError; checkpoint not shipped -> FileNotFoundError.
    """
    check_variant(variant)
    if seed is not None:
        if isinstance(seed, bool) or not isinstance(seed, numbers.Integral):
            raise ValueError(f"seed must be an int (a training seed) or None, got {seed!r}")
        seed = int(seed)
    if name == "orca":
        if seed is not None:
            raise ValueError(f"orca has no training seeds (it has no weights); got seed={seed!r}, pass none")
        _check_orca_variant(variant)
        from crowdnav_env import CrowdNavConfig
        from crowdnav_env.gym_env import make_action_space
        from crowdnav_env.observation import observation_slots
        from crowdnav_env.observation import observation_space as make_observation_space

        from ..policies import ORCAPolicy

        cfg = CrowdNavConfig(action_type="continuous")
        space = observation_space or make_observation_space(cfg, observation_slots(cfg.human_num, 1))
        return ORCAPolicy(space, make_action_space(cfg), config=cfg, safety_margin=0.0).to(device)
    path = _resolve(name, seed, variant)
    if name in SB3_NAMES:
        from ..sb3.policy import load_sb3_weights

        return load_sb3_weights(path, method=name, device=device, observation_space=observation_space)
    from ..policies import load_policy

    return load_policy(path, device=device, observation_space=observation_space)
