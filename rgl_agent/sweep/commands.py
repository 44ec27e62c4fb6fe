"""The ``crowdnav-train`` command line of a sweep's trial: the same run trained by hand, in a process
of its own (what ``crowdnav-sweep`` saves a user from typing once per trial)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from .grid import Trial

__all__ = ["option_value", "train_argv"]


def option_value(value: Any) -> str:
    """``value`` as ``crowdnav-train`` reads it back: ``true``/``false``, ``none``, a float's
    shortest round-tripping repr, a string as is, a list or mapping (``--worlds``) as JSON."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "none"
    if isinstance(value, (int, float, str)):
        return repr(value) if isinstance(value, float) else str(value)
    return json.dumps(value, sort_keys=True)


def train_argv(trial: Trial, out: str | Path) -> list[str]:
    """The arguments of ``crowdnav-train`` (without the program) that train ``trial`` into the run
    folder ``out``: ``--method``, ``--seed``, one option per grid setting (the ``env.<field>``
    settings together as one ``--env`` JSON object) and ``--no-progress``. Parsed by
    ``crowdnav-train`` they give ``trial.config`` exactly (the settings the grid leaves out are
    the defaults on both sides)."""
    argv = ["--method", trial.method, "--seed", str(trial.seed), "--out", str(out), "--no-progress"]
    env = {key[4:]: value for key, value in trial.settings if key.startswith("env.")}
    for key, value in trial.settings:
        if not key.startswith("env."):
            argv += ["--" + key.replace("_", "-"), option_value(value)]
    if env:
        argv += ["--env", json.dumps(env, sort_keys=True)]
    return argv
