"""Evaluate the shipped checkpoints two ways: the paper's protocol, and a plain SB3 pipeline.

    python examples/evaluate_pretrained.py [--methods rgl-linear mp-rgl-multistep] [--seed 0]
                                           [--episodes 100] [--sb3-episodes 20]

1. The paper's protocol (what ``crowdnav-bench`` runs on all 500 test seeds): greedy episodes on
   the first ``--episodes`` benchmark test seeds, batched across envs, summarised into Table 1's
   metrics (success, collision, extra time in s, average return) by
   :func:`rgl_agent.evaluation.evaluate`.
2. Stable-Baselines3: the same policy object goes into ``evaluate_policy`` over an SB3 VecEnv
   (:func:`crowdnav_env.vector.make_sb3_vec_env`), as any SB3 model would. The success rate
   comes from ``info["is_success"]`` through SB3's callback. The VecEnv seeds its envs
   s, s + 1, ... on the first reset only, so these episodes are not the benchmark's test seeds.
"""

from __future__ import annotations

import argparse

import numpy as np
from stable_baselines3.common.evaluation import evaluate_policy

import crowdnav_env
import rgl_agent
from crowdnav_env.vector import make_sb3_vec_env
from rgl_agent.evaluation import evaluate


def protocol_row(method: str, seed: int, episodes: int) -> str:
    """Table 1's metrics of one shipped checkpoint on the first ``episodes`` test seeds."""
    policy = rgl_agent.load_pretrained(method, seed=seed)
    summary = evaluate(policy, crowdnav_env.benchmark_seeds("test")[:episodes]).summary
    return (f"{method:18s} seed {seed}: success {summary['success']:.3f}  collision {summary['collision']:.3f}  "
            f"extra time {summary['extra_time']:.2f} s  avg. return {summary['avg_return']:.3f}")


def sb3_row(method: str, seed: int, episodes: int) -> str:
    """SB3's ``evaluate_policy`` over a 4-env DummyVecEnv, with the success rate from the infos."""
    policy = rgl_agent.load_pretrained(method, seed=seed)
    venv = make_sb3_vec_env("CrowdCircle-v0", n_envs=4, vec_env_cls="dummy", seed=10_000_000)
    successes: list[bool] = []

    def count_successes(local_vars: dict, _globals: dict) -> None:
        if local_vars["done"]:
            successes.append(bool(local_vars["info"].get("is_success", False)))

    rewards, lengths = evaluate_policy(policy, venv, n_eval_episodes=episodes, deterministic=True,
                                       return_episode_rewards=True, callback=count_successes)
    venv.close()
    return (f"{method:18s} seed {seed}: {len(rewards)} episodes, success {np.mean(successes):.3f}, "
            f"undiscounted episode reward {np.mean(rewards):.3f} +- {np.std(rewards):.3f}, "
            f"{np.mean(lengths):.1f} steps")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--methods", nargs="+", default=["rgl-linear", "mp-rgl-multistep"],
                   choices=sorted(rgl_agent.pretrained.available()), help="shipped learned methods")
    p.add_argument("--seed", type=int, default=0, help="training seed of the shipped checkpoint")
    p.add_argument("--episodes", type=int, default=100, help="test seeds for the paper's protocol (1 to 500)")
    p.add_argument("--sb3-episodes", type=int, default=20, help="episodes of SB3's evaluate_policy")
    a = p.parse_args(argv)
    if not 1 <= a.episodes <= 500:
        p.error(f"--episodes must be in 1..500 (the benchmark has 500 test seeds), got {a.episodes}")
    if a.sb3_episodes < 1:
        p.error(f"--sb3-episodes must be >= 1, got {a.sb3_episodes}")
    shipped = rgl_agent.pretrained.available()
    for m in a.methods:
        if a.seed not in shipped[m]:
            p.error(f"--seed {a.seed}: {m} ships training seeds {shipped[m]}")
    print(f"The paper's protocol, first {a.episodes} test seeds:")
    for m in a.methods:
        print("  " + protocol_row(m, a.seed, a.episodes))
    print(f"SB3 evaluate_policy, {a.sb3_episodes} episodes:")
    for m in a.methods:
        print("  " + sb3_row(m, a.seed, a.sb3_episodes))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
