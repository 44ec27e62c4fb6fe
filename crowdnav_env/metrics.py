"""Episode metrics of the paper's Table 1 (docs/env.md, "Metrics"), from what the env returns.

:class:`EpisodeRecorder` collects one episode's rewards and infos step by step;
:meth:`EpisodeRecorder.record` turns it into an :class:`EpisodeRecord`; :func:`summarize`
aggregates records of one evaluation (one method, one checkpoint) into the table's numbers.
The definitions:

- success / collision / timeout: the final event's rates;
- extra time: mean navigation time of the successful episodes minus the minimum time
  ``|goal - start| / v_pref`` (8 s in the benchmark);
- average return: mean over episodes of the mean over the episode's steps s of the discounted
  return from s, ``sum_{t>=s} gamma_step^(t-s) r_t``;
- max diff: the upper bound of the average return (a straight-line robot at v_pref that reaches
  the goal after ``round(min_time / dt)`` steps, success reward on the last) minus the average return;
- discomfort per second: steps with the discomfort term active per second of navigation;
  mean d_min in discomfort: the mean ``min_dist`` over those steps;
- path length (m) and the discounted return from t = 0.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from .config import CrowdNavConfig

__all__ = ["SUMMARY_KEYS", "EpisodeRecord", "EpisodeRecorder", "minimum_time", "return_upper_bound", "summarize"]


def minimum_time(config: CrowdNavConfig) -> float:
    """Shortest possible navigation time in s: |goal - start| / v_pref of the benchmark robot."""
    return 2.0 * config.circle_radius / config.robot_v_pref


def return_upper_bound(config: CrowdNavConfig) -> float:
    """Average return of the ideal episode: straight line at v_pref, success after
    ``round(minimum_time / dt)`` steps (32 in the benchmark: 0.6846)."""
    n = max(1, round(minimum_time(config) / config.time_step))
    g = config.gamma_step
    return config.success_reward * float(np.mean(g ** np.arange(n)))


@dataclass
class EpisodeRecord:
    """One episode's outcome. Times in s, distances in m."""

    seed: int
    event: str
    steps: int
    nav_time: float
    avg_return: float
    discounted_return: float
    discomfort_steps: int
    discomfort_min_dist_sum: float
    path_length: float
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        extra = d.pop("extra")
        return {**d, **extra}


class EpisodeRecorder:
    """Accumulates one episode: call :meth:`add` after every env step."""

    def __init__(self, config: CrowdNavConfig, seed: int, start_position: np.ndarray) -> None:
        self.config = config
        self.seed = seed
        self.rewards: list[float] = []
        self.discomfort_steps = 0
        self.discomfort_min_dist_sum = 0.0
        self.path_length = 0.0
        self._last = np.asarray(start_position, dtype=np.float64)[:2].copy()
        self.info: dict[str, Any] = {}

    def add(self, reward: float, info: dict[str, Any], position: np.ndarray) -> None:
        """reward and info of one step; position: the robot's (x, y) after the step, in m."""
        self.rewards.append(float(reward))
        if info["reward_terms"]["discomfort"] < 0.0:
            self.discomfort_steps += 1
            # the discomfort term is about agents: in worlds with obstacles read their distance only
            self.discomfort_min_dist_sum += float(info.get("min_dist_agents", info["min_dist"]))
        p = np.asarray(position, dtype=np.float64)[:2]
        self.path_length += float(np.hypot(*(p - self._last)))
        self._last = p.copy()
        self.info = info

    def record(self, **extra: Any) -> EpisodeRecord:
        g = self.config.gamma_step
        returns = []
        acc = 0.0
        for r in reversed(self.rewards):
            acc = r + g * acc
            returns.append(acc)
        return EpisodeRecord(
            seed=self.seed,
            event=self.info.get("event", "none"),
            steps=len(self.rewards),
            nav_time=float(self.info.get("time", 0.0)),
            avg_return=float(np.mean(returns[::-1])) if returns else 0.0,  # in step order: one summation order
            discounted_return=returns[-1] if returns else 0.0,
            discomfort_steps=self.discomfort_steps,
            discomfort_min_dist_sum=self.discomfort_min_dist_sum,
            path_length=self.path_length,
            extra=dict(extra),
        )


SUMMARY_KEYS = (
    "episodes", "success", "collision", "timeout", "extra_time", "nav_time", "avg_return", "max_diff",
    "discomfort_per_s", "discomfort_min_dist", "path_length", "discounted_return",
)


def summarize(records: Iterable[EpisodeRecord | dict[str, Any]], config: CrowdNavConfig) -> dict[str, float]:
    """The table's numbers for one set of episodes (NaN where undefined, e.g. no success)."""
    rows = [r.to_dict() if isinstance(r, EpisodeRecord) else r for r in records]
    n = len(rows)
    if n == 0:
        raise ValueError("summarize() needs at least one episode record")
    events = [r["event"] for r in rows]
    success_times = [r["nav_time"] for r in rows if r["event"] == "success"]
    nav_time = float(np.mean(success_times)) if success_times else math.nan
    total_time = sum(r["nav_time"] for r in rows)
    disc_steps = sum(r["discomfort_steps"] for r in rows)
    avg_return = float(np.mean([r["avg_return"] for r in rows]))
    return {
        "episodes": n,
        "success": events.count("success") / n,
        "collision": events.count("collision") / n,
        "timeout": events.count("timeout") / n,
        "extra_time": nav_time - minimum_time(config),
        "nav_time": nav_time,
        "avg_return": avg_return,
        "max_diff": return_upper_bound(config) - avg_return,
        "discomfort_per_s": disc_steps / total_time if total_time > 0 else 0.0,
        "discomfort_min_dist": sum(r["discomfort_min_dist_sum"] for r in rows) / disc_steps if disc_steps else math.nan,
        "path_length": float(np.mean([r["path_length"] for r in rows])),
        "discounted_return": float(np.mean([r["discounted_return"] for r in rows])),
    }
