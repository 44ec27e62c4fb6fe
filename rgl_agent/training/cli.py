"""``crowdnav-train``: train one method with Algorithm 1 (no prompts; resumes a run folder).

Example: ``crowdnav-train --method mp-rgl-multistep --seed 0 --out runs/mp-rgl-multistep-0``.
``crowdnav-train --algo ppo|sac|dqn|... --extractor rgl ...`` trains a Stable-Baselines3 algorithm
instead (``crowdnav-train --algo ppo --help``).
Every TrainConfig field is an option (``--il-episodes 2000 --rl-episodes 10000 ...``); ``--env``
takes JSON settings of the env (``'{"human_num": 5}'``); ``--worlds`` a JSON list of
``[weight, settings]`` pairs to train on a mix of worlds
(``'[[1, {"env_id": "CrowdCorridor-v0"}], [1, {"human_num": 10}]]'``, see TrainConfig.worlds).
Re-running the same command after an interruption resumes from the last checkpoint; ``--overwrite`` starts afresh.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import typing

from ..cli_common import ArgumentParser, CLIError, json_value, run, writable_dir
from .config import METHODS, TrainConfig

__all__ = ["main", "build_parser"]


def _parse_optional_int(s: str):
    return None if s.lower() in ("none", "") else int(s)


def _parse_optional_str(s: str) -> str | None:
    return None if s.lower() in ("none", "") else s


def build_parser() -> argparse.ArgumentParser:
    p = ArgumentParser(prog="crowdnav-train", description=__doc__.splitlines()[0])
    p.add_argument("--method", required=True, choices=METHODS, help="the method to train")
    p.add_argument("--out", required=True, help="run folder (created; resumed if it holds the same run)")
    p.add_argument("--overwrite", action="store_true", help="delete the run folder's contents first")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--stop-after-minutes", type=float, default=None,
                   help="wall-clock budget: RL stops after the current round with a validation and a checkpoint "
                        "(re-run the command to continue)")
    p.add_argument("--env", default=None, help="JSON dict of env settings (CrowdNavConfig fields)")
    p.add_argument("--worlds", default=None,
                   help='JSON list of [weight, settings] pairs: train on a mix of worlds, e.g. '
                        '\'[[1, {"env_id": "CrowdCorridor-v0"}], [1, {"human_num": 10}]]\'')
    defaults = TrainConfig()
    hints = typing.get_type_hints(TrainConfig)
    for f in dataclasses.fields(TrainConfig):
        if f.name in ("method", "env", "worlds"):
            continue
        opt = "--" + f.name.replace("_", "-")
        default = getattr(defaults, f.name)
        hint = hints[f.name]
        if hint is bool:
            p.add_argument(opt, type=_parse_bool, default=default, metavar="BOOL", help=f"default {default}")
        elif hint == typing.Optional[str]:
            # the declared default (None: the method's own), not the value TrainConfig() resolves it to
            p.add_argument(opt, type=_parse_optional_str, default=f.default, help="default: the method's own")
        elif default is None or hint in (typing.Optional[int],):
            p.add_argument(opt, type=_parse_optional_int, default=default, help=f"default {default}")
        else:
            p.add_argument(opt, type=type(default), default=default, help=f"default {default}")
    return p


def _parse_bool(s: str) -> bool:
    v = s.strip().lower()
    if v in ("1", "true", "yes", "on"):
        return True
    if v in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected true/false (or 1/0, yes/no, on/off), got {s!r}")


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    d = {f.name: getattr(args, f.name) for f in dataclasses.fields(TrainConfig)
         if f.name not in ("method", "env", "worlds")}
    d["method"] = args.method
    if args.env:
        from crowdnav_env import CrowdNavConfig

        d["env"] = CrowdNavConfig.from_kwargs(**json_value("--env", args.env, dict, "a JSON object of env settings"))
    if args.worlds:
        d["worlds"] = json_value("--worlds", args.worlds, list, "a JSON list of [weight, settings] pairs")
    return TrainConfig(**d)


def _body(argv: list[str] | None) -> int:
    args = build_parser().parse_args(argv)
    from .trainer import Trainer

    config = config_from_args(args)
    if args.stop_after_minutes is not None and not args.stop_after_minutes > 0:
        raise CLIError(f"--stop-after-minutes must be > 0, got {args.stop_after_minutes}")
    writable_dir(args.out)
    trainer = Trainer(config, args.out, overwrite=args.overwrite, progress=not args.no_progress)
    trainer.learn(stop_after_s=None if args.stop_after_minutes is None else 60 * args.stop_after_minutes)
    report = trainer.timing_report()
    print(json.dumps({"out": args.out, "stopped_early": trainer.stopped_early,
                      "rl_episodes_done": trainer.state.rl_episodes, "best_val_avg_return": trainer.state.best_val,
                      "best_episode": trainer.state.best_episode, "timing": report}, indent=2))
    return 0


def main(argv: list[str] | None = None) -> int:
    """``crowdnav-train --method ...`` trains with Algorithm 1; ``crowdnav-train --algo ...`` trains a
    Stable-Baselines3 algorithm with this package's features extractors (:mod:`rgl_agent.sb3.train`)."""
    args = list(sys.argv[1:] if argv is None else argv)
    if any(a == "--algo" or a.startswith("--algo=") for a in args):
        from ..sb3.train import main as sb3_main

        return sb3_main(args)
    return run("crowdnav-train", _body, args)


if __name__ == "__main__":
    sys.exit(main())
