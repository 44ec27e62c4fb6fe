"""Does MP-RGL's learned motion model make it slow? Evaluate trained MP-RGL checkpoints with their
value network unchanged but the humans' next states from (a) the learned state predictor f_P (as
trained and shipped) or (b) linear propagation p + v dt (RGL-Linear's model), each at d = 1 (all 81
actions) and d = 2, w = 2. Also the predictors' one-step error on the humans' real next positions
along the learned-model d = 2 episodes.

    python benchmarks/experiments/ablations/model_swap.py LABEL=CHECKPOINT [...] [--episodes 500] \
        [--split test] [--out benchmarks/experiments/ablations/model_swap.md]

Greedy actions, one process, torch threads 1. Diagnostic only: nothing here is shipped or tuned.
"""
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from diagnostics import checkpoint_parser, greedy_episodes, parse_checkpoints, write_report  # noqa: E402

from crowdnav_env import benchmark_seeds  # noqa: E402
from rgl_agent.models import LinearModel  # noqa: E402
from rgl_agent.policies import load_policy  # noqa: E402


def prediction_error(policy, episodes) -> dict[str, float]:
    """Mean one-step human position error (m) of the policy's model and of the linear model,
    over all steps of ``episodes`` (humans' real next positions from the episode)."""
    lin = LinearModel(policy.config.kinematics, policy.config.time_step)
    err = {"learned": [], "linear": []}
    for e in episodes:
        robot = torch.from_numpy(np.stack([o["robot"] for o in e.obs]))
        humans = torch.from_numpy(np.stack([o["humans"] for o in e.obs]))
        mask = torch.from_numpy(np.stack([o["mask"] for o in e.obs]))
        real = humans[1:, :, :2]
        with torch.no_grad():
            for name, model in (("learned", policy.model), ("linear", lin)):
                pred = model.predict_humans(robot[:-1], humans[:-1], mask[:-1])[..., :2]
                d = torch.linalg.norm(pred - real, dim=-1)[mask[:-1].bool()]
                err[name].append(d.numpy())
    return {k: float(np.concatenate(v).mean()) for k, v in err.items()}


def main() -> None:
    ap = checkpoint_parser(__file__, "LABEL=CHECKPOINT (MP-RGL checkpoints)")
    a = ap.parse_args()
    torch.set_num_threads(1)
    seeds = benchmark_seeds(a.split)[:a.episodes]
    rows, t0 = [], time.time()
    for label, path in parse_checkpoints(ap, a.runs):
        policy = load_policy(path)
        if policy.motion_net is None:
            ap.error(f"{label!r} ({path}) is a {policy.method} checkpoint; model_swap needs MP-RGL's learned model")
        learned, linear = policy.model, LinearModel(policy.config.kinematics, policy.config.time_step)
        err = None
        for model_name, model in (("learned", learned), ("linear", linear)):
            policy.planner.model = model
            for d, w in ((1, None), (2, 2)):
                policy.set_planning(d, w)
                s, eps = greedy_episodes(policy, seeds, policy.config)
                if model_name == "learned" and d == 2:
                    policy.planner.model = learned
                    err = prediction_error(policy, eps)
                rows.append(f"| {label} | {model_name} | {d} | {w or 81} | {s['success']:.3f} | {s['collision']:.3f} | "
                            f"{s['timeout']:.3f} | {s['extra_time']:.2f} | {s['avg_return']:.3f} |")
                print(rows[-1], flush=True)
        policy.planner.model = learned
        rows.append(f"| {label} | one-step human position error (m), learned / linear | | | "
                    f"{err['learned']:.4f} / {err['linear']:.4f} | | | | |")
        print(rows[-1], flush=True)
    write_report(a.out, f"MP-RGL with its learned motion model or with linear propagation ({a.episodes} {a.split} "
                 "seeds)",
                 __file__, t0,
                 "Same value network f_V in every row of a checkpoint; only the humans' predicted next states and the "
                 "planning budget change. Error rows: mean distance (m) between predicted and real next human "
                 "position, over every step of the learned-model d = 2 episodes.",
                 ["checkpoint", "human model", "d", "w", "success", "collision", "timeout", "extra time (s)",
                  "avg return"], rows)


if __name__ == "__main__":
    main()
