"""The sweep's grid: methods x seeds x settings, validated into a list of training trials.

A grid is a mapping (from the command line or a JSON/YAML file)::

    {"methods": ["rgl-linear", "mp-rgl-multistep"], "seeds": [0, 1],
     "settings": {"il_episodes": 10, "rl_episodes": [20, 40], "env.human_num": 5},
     "eval": {"split": "test", "episodes": 100, "checkpoint": "best"}}

A list value is an axis of the grid (every value is crossed with every other axis); any other
value is fixed. Settings are :class:`~rgl_agent.training.config.TrainConfig` fields, or
``env.<field>`` for a field of the env's :class:`~crowdnav_env.CrowdNavConfig` (an ``env`` mapping
is read as those keys). Every trial is validated here, before any work: a bad grid raises one
:class:`GridError` naming the bad entry and what is valid.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from crowdnav_env import CrowdNavConfig

from ..training.config import METHODS, TrainConfig

__all__ = ["GRID_KEYS", "EvalSettings", "GridError", "SweepGrid", "Trial", "load_grid_file"]

GRID_KEYS = ("methods", "seeds", "settings", "eval")
CHECKPOINTS = ("best", "final")
SPLITS = ("test", "val")
_RESERVED = ("method", "seed")


class GridError(ValueError):
    """The grid cannot be run; the message names the bad entry and what is valid."""


def _scalar_type(hint: Any) -> tuple[type, bool]:
    """(the scalar type, whether None is allowed) of a TrainConfig / CrowdNavConfig field hint."""
    args = typing.get_args(hint)
    if typing.get_origin(hint) in (typing.Union, types.UnionType) and type(None) in args:
        rest = [a for a in args if a is not type(None)]
        hint, optional = (rest[0] if len(rest) == 1 else object), True
    else:
        optional = False
    # the plain scalars are checked here; anything else (e.g. the env's ``orca`` mapping) by the config
    return (hint if hint in (int, float, bool, str) else object), optional


def _coerce(key: str, value: Any, hint: Any) -> Any:
    """``value`` as the field's type (an int where a float is expected becomes that float, so that
    ``1`` and ``1.0`` name the same trial); a value of another type raises GridError."""
    typ, optional = _scalar_type(hint)
    if value is None:
        if optional:
            return None
        raise GridError(f"setting {key}: None is not allowed (expected {typ.__name__})")
    if typ is object:
        return value
    if typ is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if typ is not bool and isinstance(value, bool) or not isinstance(value, typ):
        expected = typ.__name__ + (" or None" if optional else "")
        raise GridError(f"setting {key}: expected {expected}, got {value!r} ({type(value).__name__})")
    return value


_TRAIN_HINTS = {k: v for k, v in typing.get_type_hints(TrainConfig).items() if k not in ("env", *_RESERVED)}
_ENV_HINTS = typing.get_type_hints(CrowdNavConfig)


def valid_setting_keys() -> list[str]:
    """Every key a grid's ``settings`` may hold."""
    return sorted(_TRAIN_HINTS) + ["env." + k for k in sorted(_ENV_HINTS)]


def _setting_hint(key: str) -> Any:
    if key in _RESERVED:
        raise GridError(f"setting {key!r} is an axis of its own: use {key}s (--{key}s) instead")
    if key.startswith("env."):
        name = key[4:]
        if name in _ENV_HINTS:
            return _ENV_HINTS[name]
    elif key in _TRAIN_HINTS:
        return _TRAIN_HINTS[key]
    raise GridError(f"unknown setting {key!r}; valid settings are {valid_setting_keys()}")


@dataclass(frozen=True)
class Trial:
    """One training run of the grid: a method, a seed and the grid point's other settings.

    settings: the grid point's settings besides method and seed, as sorted (key, value) pairs
    (``env.<field>`` keys for env settings). label: the table row the trial's seed belongs to.
    config: the full, validated training configuration.
    """

    method: str
    seed: int
    settings: tuple[tuple[str, Any], ...]
    label: str
    config: TrainConfig

    @property
    def settings_hash(self) -> str:
        """8 hex digits of SHA-256 over the settings (canonical JSON): the same settings always
        give the same run folder name."""
        text = json.dumps(dict(self.settings), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:8]

    @property
    def name(self) -> str:
        """The run folder's name, e.g. ``rgl-linear__seed0__1a2b3c4d``."""
        return f"{self.method}__seed{self.seed}__{self.settings_hash}"


@dataclass(frozen=True)
class EvalSettings:
    """How the eval stage evaluates each trained trial: ``episodes`` first seeds (None: all) of
    the benchmark ``split``, with the run folder's ``checkpoint`` (best validation or final)."""

    split: str = "test"
    episodes: int | None = None
    checkpoint: str = "best"

    def __post_init__(self) -> None:
        if self.split not in SPLITS:
            raise GridError(f"eval split must be one of {list(SPLITS)}, got {self.split!r}")
        if self.checkpoint not in CHECKPOINTS:
            raise GridError(f"eval checkpoint must be one of {list(CHECKPOINTS)}, got {self.checkpoint!r}")
        if self.episodes is not None and (isinstance(self.episodes, bool) or not isinstance(self.episodes, int)
                                          or self.episodes < 1):
            raise GridError(f"eval episodes must be None or an integer >= 1, got {self.episodes!r}")

    @classmethod
    def from_mapping(cls, d: Mapping[str, Any]) -> EvalSettings:
        valid = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(d) - set(valid))
        if unknown:
            raise GridError(f"unknown eval setting(s) {unknown}; valid are {valid}")
        return cls(**d)


def _axis(key: str, value: Any) -> list[Any]:
    values = list(value) if isinstance(value, (list, tuple)) else [value]
    if not values:
        raise GridError(f"empty grid: {key} has no values")
    seen = []
    for v in values:
        if v in seen:
            raise GridError(f"duplicate trials: value {v!r} appears twice in {key}")
        seen.append(v)
    return values


@dataclass(frozen=True)
class SweepGrid:
    """A validated grid: ``methods`` x ``seeds`` x the axes of ``settings``."""

    methods: tuple[str, ...]
    seeds: tuple[int, ...]
    settings: tuple[tuple[str, tuple[Any, ...]], ...]
    eval: EvalSettings = EvalSettings()

    @classmethod
    def from_mapping(cls, d: Mapping[str, Any]) -> SweepGrid:
        """Validate a grid mapping (see the module docstring); raises GridError."""
        if not isinstance(d, Mapping):
            raise GridError(f"a grid must be a mapping with keys {list(GRID_KEYS)}, got {type(d).__name__}")
        unknown = sorted(set(d) - set(GRID_KEYS))
        if unknown:
            raise GridError(f"unknown grid key(s) {unknown}; valid are {list(GRID_KEYS)}")
        if "methods" not in d or "seeds" not in d:
            raise GridError("a grid needs methods and seeds (--methods, --seeds)")
        methods = _axis("methods", d["methods"])
        for m in methods:
            if m not in METHODS:
                raise GridError(f"unknown method {m!r}; valid methods are {list(METHODS)}")
        seeds = _axis("seeds", d["seeds"])
        for s in seeds:
            if isinstance(s, bool) or not isinstance(s, int) or s < 0:
                raise GridError(f"seeds must be integers >= 0, got {s!r}")
        raw = d.get("settings", {}) or {}
        if not isinstance(raw, Mapping):
            raise GridError("settings must be a mapping of setting -> value or list of values, "
                            f"got {type(raw).__name__}")
        flat: dict[str, Any] = {}
        for key, value in raw.items():
            if key == "env":
                if not isinstance(value, Mapping):
                    raise GridError(f"settings env must be a mapping of env settings, got {value!r}")
                items = [("env." + k, v) for k, v in value.items()]
            else:
                items = [(key, value)]
            for k, v in items:
                if k in flat:
                    raise GridError(f"setting {k} is given twice")
                hint = _setting_hint(k)
                flat[k] = tuple(_coerce(k, x, hint) for x in _axis(k, v))
                if len(set(map(repr, flat[k]))) < len(flat[k]):
                    raise GridError(f"duplicate trials: setting {k} has equal values {list(flat[k])}")
        ev = d.get("eval", {}) or {}
        if not isinstance(ev, (Mapping, EvalSettings)):
            raise GridError(f"eval must be a mapping with keys split, episodes, checkpoint, got {ev!r}")
        ev = ev if isinstance(ev, EvalSettings) else EvalSettings.from_mapping(ev)
        grid = cls(tuple(methods), tuple(seeds), tuple(sorted(flat.items())), ev)
        grid.trials()  # validates every trial's configuration
        return grid

    def to_dict(self) -> dict[str, Any]:
        """The grid as a mapping :meth:`from_mapping` reads back (list values for every axis)."""
        return {"methods": list(self.methods), "seeds": list(self.seeds),
                "settings": {k: list(v) for k, v in self.settings}, "eval": dataclasses.asdict(self.eval)}

    def trials(self) -> list[Trial]:
        """Every trial, method-major, then settings point, then seed; raises GridError for a
        grid point that TrainConfig rejects or two grid points that give the same run."""
        keys = [k for k, _ in self.settings]
        varying = [k for k, v in self.settings if len(v) > 1]
        trials, seen = [], {}
        for method in self.methods:
            for point in itertools.product(*(v for _, v in self.settings)):
                settings = tuple(zip(keys, point))
                label = method if not varying else (
                    method + " (" + ", ".join(f"{k}={v}" for k, v in settings if k in varying) + ")")
                for seed in self.seeds:
                    config = _config(method, seed, settings)
                    trial = Trial(method, seed, settings, label, config)
                    canonical = json.dumps(config.to_dict(), sort_keys=True)
                    if canonical in seen:
                        raise GridError(f"duplicate trials: {trial.name} and {seen[canonical]} are the same run")
                    seen[canonical] = trial.name
                    trials.append(trial)
        return trials


def _config(method: str, seed: int, settings: tuple[tuple[str, Any], ...]) -> TrainConfig:
    train = {k: v for k, v in settings if not k.startswith("env.")}
    env = {k[4:]: v for k, v in settings if k.startswith("env.")}
    where = f"{method} seed {seed} " + (", ".join(f"{k}={v!r}" for k, v in settings) or "(defaults)")
    try:
        env_config = CrowdNavConfig.from_kwargs(**env)
        return TrainConfig(method=method, seed=seed, env=env_config, **train)
    except (ValueError, TypeError) as e:
        raise GridError(f"invalid trial {where}: {e}") from None


def load_grid_file(path: str | Path) -> dict[str, Any]:
    """The grid mapping in a ``.json`` or ``.yaml``/``.yml`` file (YAML needs pyyaml)."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise GridError(f"cannot read grid file {str(path)!r}: {e.strerror}") from None
    suffix = path.suffix.lower()
    if suffix in (".yaml", ".yml"):
        try:
            import yaml
        except ImportError:
            raise GridError(f"grid file {str(path)!r} is YAML but pyyaml is not installed: "
                            "pip install pyyaml, or write the grid as JSON") from None
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as e:
            raise GridError(f"grid file {str(path)!r} is not valid YAML: {e}") from None
    elif suffix == ".json":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as e:
            raise GridError(f"grid file {str(path)!r} is not valid JSON: {e}") from None
    else:
        raise GridError(f"grid file {str(path)!r}: expected a .json, .yaml or .yml file")
    if not isinstance(data, dict):
        raise GridError(f"grid file {str(path)!r} must hold a mapping with keys {list(GRID_KEYS)}")
    return data
