"""Seed splits of the benchmark. Each seed determines a whole episode through ``reset(seed=s)``.

- ``"test"``: 500 seeds, 1000 .. 1499 (the paper's 500 test cases).
- ``"val"``: 100 seeds, 100 .. 199 (validation during training).
- Training draws its episode seeds from ``TRAIN_SEED_RANGE`` = [10_000, 2**31), disjoint from both.
"""

from __future__ import annotations

__all__ = ["benchmark_seeds", "TRAIN_SEED_RANGE", "SPLITS"]

SPLITS = {"val": range(100, 200), "test": range(1000, 1500)}
TRAIN_SEED_RANGE = (10_000, 2**31)


def benchmark_seeds(split: str = "test") -> list[int]:
    """The seeds of a split: ``"test"`` (500) or ``"val"`` (100)."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {sorted(SPLITS)}, got {split!r}")
    return list(SPLITS[split])
