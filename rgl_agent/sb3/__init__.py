"""SB3-native learning on the crowd-navigation envs: relational-graph and attention features
extractors, potential-based progress shaping, an ORCA behaviour-cloning warm start, a training
entry point (``python -m rgl_agent.sb3.train``) and a loader that evaluates a saved model like
this package's other policies."""

from __future__ import annotations

from .bc import Demonstrations, collect_demonstrations, pretrain
from .extractors import AttentionExtractor, RelationalGraphExtractor
from .policy import SB3Policy, load_sb3_policy
from .shaping import ProgressRewardVecWrapper, ProgressRewardWrapper

__all__ = [
    "AttentionExtractor",
    "Demonstrations",
    "ProgressRewardVecWrapper",
    "ProgressRewardWrapper",
    "RelationalGraphExtractor",
    "SB3Policy",
    "collect_demonstrations",
    "load_sb3_policy",
    "pretrain",
]
