"""Ship a trained PPO-RGL run as ``rgl_agent/pretrained/ppo-rgl-seed<k>.safetensors`` (its policy
weights and run configuration; loads without unpickling) and ``.json`` (its validation and test
results).

    python benchmarks/experiments/sb3/export_pretrained.py RUN_FOLDER   (its model zip: our own file, SB3 unpickles it)

The shipped model is the one the run's ``eval.json`` is about: ``best.zip`` (best validation average
return) for a run trained with ``--select-best``, else the final ``model.zip``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from crowdnav_env.atomic import atomic_write
from rgl_agent.sb3.policy import load_sb3_policy, save_sb3_weights
from rgl_agent.sb3.train import SB3TrainConfig

REPO = Path(__file__).resolve().parents[3]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path, help="a finished run folder of crowdnav-train --algo ppo")
    ap.add_argument("--dest", type=Path, default=REPO / "rgl_agent" / "pretrained", help="folder to ship into")
    a = ap.parse_args(argv)
    saved = json.loads((a.run / "config.json").read_text())
    config = SB3TrainConfig(**{k: v for k, v in saved.items() if k != "resolved"})
    model_file = "best.zip" if config.select_best else "model.zip"
    policy = load_sb3_policy(a.run / model_file)  # our own file: SB3's zip unpickles
    name = f"ppo-rgl-seed{config.seed}"
    save_sb3_weights(policy.model, config, a.dest / f"{name}.safetensors")
    record = {"method": "ppo-rgl", "seed": config.seed, "train_config": saved,
              "model": model_file, "validation": json.loads((a.run / "eval.json").read_text())}
    if (a.run / "test.json").is_file():
        record["test"] = json.loads((a.run / "test.json").read_text())
    atomic_write(a.dest / f"{name}.json", json.dumps(record, indent=2) + "\n")
    print(a.dest / f"{name}.safetensors")


if __name__ == "__main__":
    main()
