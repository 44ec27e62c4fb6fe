"""Training (the paper's Algorithm 1): imitation learning from ORCA, then RL with planning.

``Trainer(TrainConfig(method="mp-rgl-multistep", seed=0), "runs/x").learn()``; or the command
line ``crowdnav-train --method mp-rgl-multistep --seed 0 --out runs/x``.
"""

from .config import METHODS, TrainConfig, TrainConfigError
from .memory import ReplayMemory, td_targets
from .records import Timing, TrainState
from .rollout import UPPER_BOUND_RETURN, evaluate, summarize
from .trainer import (
    EPISODE_FIELDS,
    IL_FIELDS,
    PHASE_BATCH,
    PHASE_EXPLORE,
    PHASE_IL,
    PHASE_INIT,
    PHASE_RL,
    PHASE_SHUFFLE,
    VAL_FIELDS,
    RunFolderError,
    Trainer,
    derive_seed,
    episode_seed,
    flush_denormals,
)

__all__ = [
    "EPISODE_FIELDS",
    "IL_FIELDS",
    "METHODS",
    "PHASE_BATCH",
    "PHASE_EXPLORE",
    "PHASE_IL",
    "PHASE_INIT",
    "PHASE_RL",
    "PHASE_SHUFFLE",
    "UPPER_BOUND_RETURN",
    "VAL_FIELDS",
    "ReplayMemory",
    "RunFolderError",
    "Timing",
    "TrainConfig",
    "TrainConfigError",
    "TrainState",
    "Trainer",
    "derive_seed",
    "episode_seed",
    "evaluate",
    "flush_denormals",
    "summarize",
    "td_targets",
]
