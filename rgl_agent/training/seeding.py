"""The seeds of a training run: every random stream is derived from the run seed and named keys.

A stream's key is (run seed, phase, index): the env seed of IL demonstration i is
``episode_seed(seed, PHASE_IL, i)``, the minibatches after RL round k use
``derive_seed(seed, PHASE_BATCH, first episode of k)``, and so on, so a resumed run draws exactly
what the uninterrupted run draws, whatever process or round boundary it restarts at.
"""

from __future__ import annotations

import numpy as np

from crowdnav_env import TRAIN_SEED_RANGE

__all__ = [
    "PHASE_BATCH",
    "PHASE_EXPLORE",
    "PHASE_IL",
    "PHASE_INIT",
    "PHASE_RL",
    "PHASE_SHUFFLE",
    "derive_seed",
    "episode_seed",
]

#: The phase keys of the random streams: IL and RL episode seeds, RL exploration, RL minibatches,
#: IL epoch shuffles, the relational graphs' initial weights.
PHASE_IL, PHASE_RL, PHASE_EXPLORE, PHASE_BATCH, PHASE_SHUFFLE, PHASE_INIT = 1, 2, 3, 4, 5, 6


def derive_seed(*keys: int) -> int:
    """A 63-bit seed from integer keys (the run seed first), independent across keys."""
    a, b = np.random.SeedSequence([int(k) for k in keys]).generate_state(2, np.uint32)
    return (int(a) << 31) ^ int(b)


def episode_seed(seed: int, phase: int, index: int) -> int:
    """The env seed of training episode ``index`` of ``phase``, in ``TRAIN_SEED_RANGE``."""
    lo, hi = TRAIN_SEED_RANGE
    return lo + derive_seed(seed, phase, index) % (hi - lo)
