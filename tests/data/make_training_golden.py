"""Record (or check) the golden values of three tiny seeded training runs.

``python tests/data/make_training_golden.py`` runs a tiny schedule (4 IL episodes, 3 IL epochs,
16 RL episodes with updates, validations on 3 seeds) of each of rgl-linear, mp-rgl-multistep and
lm-sarl-linear, and writes ``tests/data/training_golden.json``: every update's value and motion
loss (IL and RL, in order), the sha256 of every tensor of the final policy and target network,
the counters of ``last.pt``, and the rows of ``episodes.csv``, ``il.csv`` and ``val.csv`` without
their wall-clock column. ``--check`` compares a fresh run with the file instead of writing it.
``tests/test_trainer_golden.py`` imports this module and asserts exact equality, also for runs
that are stopped in the middle of RL and resumed from their run folder.

The values were first recorded from the ``Trainer`` before it was split into phase modules
(commit 5855aec); the split must leave them bit-identical.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

import torch

GOLDEN = Path(__file__).with_name("training_golden.json")
METHODS = ("rgl-linear", "mp-rgl-multistep", "lm-sarl-linear")
#: The tiny schedule (TrainConfig keyword arguments; ``env`` as CrowdNavConfig keyword arguments).
SCHEDULE: dict[str, Any] = {
    "seed": 7, "il_episodes": 4, "il_epochs": 3, "rl_episodes": 16, "train_batches": 3, "batch_size": 16,
    "memory_capacity": 2000, "val_episodes": 3, "val_interval": 8, "checkpoint_interval": 4,
    "target_update_interval": 4, "num_envs": 2, "epsilon_decay_episodes": 8,
    "env": {"human_num": 3, "time_limit": 12.0},
}
WALL_CLOCK = "wall_s"


def config(method: str, **changes: Any):
    from crowdnav_env import CrowdNavConfig
    from rgl_agent.training import TrainConfig

    kw = {**SCHEDULE, **changes}
    kw["env"] = CrowdNavConfig(**kw["env"])
    return TrainConfig(method=method, **kw)


def _record_losses(trainer, losses: list[list[float]]) -> None:
    """Append every update's (value loss, motion loss) of ``trainer`` to ``losses``."""
    updater = trainer.updater
    step = updater.step

    def recording(*args, **kwargs):
        lv, lm = step(*args, **kwargs)
        losses.append([float(lv), float(lm)])
        return lv, lm

    updater.step = recording


def _sha256(state: dict[str, torch.Tensor]) -> dict[str, str]:
    return {k: hashlib.sha256(v.detach().contiguous().numpy().tobytes()).hexdigest() for k, v in state.items()}


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return [{k: v for k, v in r.items() if k != WALL_CLOCK} for r in csv.DictReader(f)]


def _learn(trainer, losses: list[list[float]], **learn_kwargs: Any):
    _record_losses(trainer, losses)
    return trainer.learn(**learn_kwargs)


def run(method: str, out: Path, resume: str | None = None) -> dict[str, Any]:
    """The golden values of ``method``'s tiny run in the (new) run folder ``out``.

    resume: None (one uninterrupted ``learn()``) or ``"stop"`` (``learn(stop_after_s=0)`` stops
    after the first RL round, then ``Trainer.load(out)`` resumes it; that stop validates once more
    than the uninterrupted run, see the test)."""
    from rgl_agent.training import Trainer

    cfg = config(method)
    losses: list[list[float]] = []
    if resume is None:
        tr = _learn(Trainer(cfg, out, progress=False), losses)
    elif resume == "stop":
        first = _learn(Trainer(cfg, out, progress=False), losses, stop_after_s=0.0)
        assert first.stopped_early and first.state["stage"] == "rl", "the first learn() was meant to stop mid-RL"
        tr = _learn(Trainer.load(out, progress=False), losses)
    else:
        raise ValueError(f"resume must be None or 'stop', got {resume!r}")
    return values(tr, out, losses)


def resume(out: Path) -> dict[str, Any]:
    """The golden values of the run in ``out`` resumed to its end (``losses``: the resumed part's)."""
    from rgl_agent.training import Trainer

    losses: list[list[float]] = []
    return values(_learn(Trainer.load(out, progress=False), losses), out, losses)


def values(trainer, out: Path, losses: list[list[float]]) -> dict[str, Any]:
    """What the golden file holds of a finished ``trainer`` with run folder ``out``."""
    from rgl_agent.training.checkpoint import load_checkpoint

    return {
        "config": trainer.config.to_dict(),
        "losses": losses,
        "policy_sha256": _sha256(trainer.policy.state_dict()),
        "target_sha256": _sha256(trainer.target_net.state_dict()),
        "state": load_checkpoint(out / "last.pt")["state"],
        "episodes": _rows(out / "episodes.csv"),
        "il": _rows(out / "il.csv"),
        "val": _rows(out / "val.csv"),
    }


def run_all() -> dict[str, Any]:
    with tempfile.TemporaryDirectory() as tmp:
        return {"schedule": SCHEDULE, "methods": {m: run(m, Path(tmp) / m) for m in METHODS}}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--check", action="store_true",
                   help="compare a fresh run with the golden file instead of writing it")
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    got = json.loads(json.dumps(run_all()))  # what the file would hold (tuples as lists, floats as JSON reads them)
    if a.check:
        want = json.loads(GOLDEN.read_text())
        bad = [m for m in METHODS if got["methods"][m] != want["methods"][m]]
        print("golden values equal" if not bad else f"golden values differ for {bad}")
        return 1 if bad else 0
    from crowdnav_env.atomic import atomic_write

    atomic_write(GOLDEN, json.dumps(got, indent=1, sort_keys=True) + "\n")
    print(f"wrote {GOLDEN}")
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # this checkout's packages, not an installed copy
    sys.exit(main())
