"""Training (the paper's Algorithm 1): imitation learning from ORCA, then RL with planning.

``Trainer(TrainConfig(method="mp-rgl-multistep", seed=0), "runs/x").learn()``; or the command
line ``crowdnav-train --method mp-rgl-multistep --seed 0 --out runs/x``.
"""

from .config import METHODS, TrainConfig, TrainConfigError
from .memory import ReplayMemory, td_targets
from .rollout import evaluate, summarize, UPPER_BOUND_RETURN
from .trainer import RunFolderError, Trainer, derive_seed, episode_seed

__all__ = ["TrainConfig", "TrainConfigError", "METHODS", "Trainer", "RunFolderError", "ReplayMemory", "td_targets",
           "evaluate", "summarize", "episode_seed", "derive_seed", "UPPER_BOUND_RETURN"]
