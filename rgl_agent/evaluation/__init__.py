"""Evaluation: one function runs a policy over seeds and returns per-episode records and the
paper's metrics; one function resolves a name to a policy; the benchmark table (``crowdnav-bench``).

    from rgl_agent.evaluation import PolicySpec, evaluate
    result = evaluate(PolicySpec("mp-rgl-multistep", train_seed=0), seeds, {"human_num": 10}, workers=2)
    result.summary["success"], result.records[0]

The runner lives in the agent package (not in a package of its own) because training validates
with the same function, and the agents already depend on the env.
"""

from .chunk_store import ChunkStore
from .evaluate import (
    BACKENDS,
    CASES,
    CHUNK,
    EvalJob,
    Evaluation,
    case_seeds,
    env_settings_for,
    evaluate,
    evaluate_jobs,
    evaluate_specs,
)
from .resolve import PolicySpec, resolve_policy

__all__ = ["Evaluation", "evaluate", "evaluate_specs", "evaluate_jobs", "EvalJob", "ChunkStore", "env_settings_for",
           "case_seeds", "PolicySpec", "resolve_policy", "CHUNK", "BACKENDS", "CASES"]
