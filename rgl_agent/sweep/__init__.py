"""Sweeps on Ray: a grid of methods x seeds x settings, each trial a ``crowdnav-train`` run folder
run as a Ray task, the finished trials benchmarked and gathered into one table.

The command is ``crowdnav-sweep`` (:mod:`rgl_agent.sweep.cli`). Importing this package does not
import Ray; everything Ray-specific is in :mod:`rgl_agent.sweep.ray_backend` (``init_ray``,
``run_trials``, ``run_chunks_on_ray``), which needs ``pip install "crowdnav-rgl[distributed]"``.
"""

from __future__ import annotations

from .driver import STAGES, run_sweep
from .grid import EvalSettings, GridError, SweepGrid, Trial, load_grid_file
from .trial import DONE_MARKER, is_finished, train_run_folder

__all__ = [
           "DONE_MARKER",
           "STAGES",
           "EvalSettings",
           "GridError",
           "SweepGrid",
           "Trial",
           "is_finished",
           "load_grid_file",
           "run_sweep",
           "train_run_folder",
]
