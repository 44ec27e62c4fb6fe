"""What training needs from the shared episode loop (:mod:`rgl_agent.rollout`) and the one
evaluation function (:mod:`rgl_agent.evaluation`): greedy validation of the policy being trained,
and the Table 1 metrics of finished episodes (``crowdnav_env.metrics``)."""

from __future__ import annotations

from typing import Sequence

from crowdnav_env import CrowdNavConfig, metrics
from crowdnav_env.gym_env import CrowdNavEnv
from crowdnav_env.metrics import return_upper_bound

from ..rollout import (
    Episode,
    discounted_returns,
    greedy_chooser,
    make_envs,
    orca_chooser,
    planner_chooser,
    run_episodes,
    stack_observations,
)

__all__ = ["Episode", "run_episodes", "summarize", "make_envs", "stack_observations", "orca_chooser",
           "planner_chooser", "greedy_chooser", "discounted_returns", "evaluate", "UPPER_BOUND_RETURN"]

#: Avg. Return of the straight-line robot reaching the goal at 8 s: (1/32) sum_j gamma^j.
UPPER_BOUND_RETURN = return_upper_bound(CrowdNavConfig())


def summarize(episodes: Sequence[Episode], config: CrowdNavConfig) -> dict[str, float]:
    """The Table 1 metrics of finished episodes (``crowdnav_env.metrics.summarize`` of their records)."""
    return metrics.summarize([e.record for e in episodes], config)


def evaluate(policy, seeds: Sequence[int], config: CrowdNavConfig | None = None, num_envs: int = 100,
             envs: Sequence[CrowdNavEnv] | None = None) -> dict[str, float]:
    """The validation summary of ``policy``'s greedy episodes on ``seeds`` (``num_envs`` at a time,
    or on the given ``envs``), computed by :func:`rgl_agent.evaluation.evaluate`."""
    from ..evaluation import evaluate as evaluate_policy

    config = policy.config if config is None else config
    if envs is None:
        envs = make_envs(config, max(1, min(num_envs, len(seeds))), action_type="discrete")
    return evaluate_policy(policy, seeds, config, envs=envs).summary
