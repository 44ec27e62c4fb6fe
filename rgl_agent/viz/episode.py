"""Running one episode for a picture: the policy acts through ``predict`` (exactly as without
any visualisation), and its :meth:`explain` output is recorded next to each scene.

The env is used through its public API (``reset``, ``step``, observations and ``info``); scenes
are built from the observations. Nothing here changes the episode: ``explain`` only reads
the policy's networks (no RNG draws), and drawing happens on copies.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from crowdnav_env import CrowdNavConfig
from crowdnav_env.render import Scene, require_matplotlib, scene_extent

from .overlays import Explanation

__all__ = ["Episode", "run_episode", "plot_trajectory", "HUMAN_COLORS"]

HUMAN_COLORS = ("tab:blue", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan", "tab:red",
                "tab:orange", "tab:gray")


@dataclass
class Episode:
    """One recorded episode. scenes: T + 1 snapshots (after reset, then after each step);
    explanations: T entries, the policy's explanation of the decision taken at scene t (None
    for policies without ``explain``, or when not asked for); actions: T actions as passed to
    ``env.step``; rewards: T floats; infos: T info dicts; event: the final info's event."""

    seed: int | None
    scenes: list[Scene] = field(default_factory=list)
    explanations: list[Explanation | None] = field(default_factory=list)
    observations: list[dict[str, np.ndarray]] = field(default_factory=list)
    actions: list[Any] = field(default_factory=list)
    rewards: list[float] = field(default_factory=list)
    infos: list[dict] = field(default_factory=list)

    @classmethod
    def from_rollout(cls, rolled, infos: list[dict], explanations: list[Explanation | None] | None = None) -> Episode:
        """From an episode of :func:`rgl_agent.rollout.run_episodes` run with ``keep_obs`` and its T
        step infos (explanations: None for none)."""
        times = [0.0] + [float(info["time"]) for info in infos]
        observations = [{k: np.array(v, copy=True) for k, v in o.items()} for o in rolled.obs]
        return cls(seed=rolled.seed, scenes=[Scene.from_observation(o, t) for o, t in zip(rolled.obs, times)],
                   explanations=list(explanations) if explanations is not None else [None] * len(infos),
                   observations=observations, actions=list(rolled.actions), rewards=list(rolled.rewards),
                   infos=[dict(info) for info in infos])

    @property
    def event(self) -> str:
        return self.infos[-1]["event"] if self.infos else "none"

    @property
    def outcome(self) -> str:
        """The event, or "stopped after T steps" when the episode was cut short."""
        e = self.event
        return e if e != "none" else f"stopped after {len(self.actions)} steps"

    @property
    def robot_positions(self) -> np.ndarray:
        """(T + 1, 2) robot positions in m."""
        return np.stack([s.robot_position[0] for s in self.scenes])

    @property
    def human_positions(self) -> np.ndarray:
        """(T + 1, N, 2) positions of the real humans in m."""
        return np.stack([s.human_position for s in self.scenes])


def run_episode(env, policy, seed: int | None = None, explain: bool = True, max_steps: int | None = None,
                deterministic: bool = True) -> Episode:
    """Run ``policy`` in the Gymnasium ``env`` from ``reset(seed=seed)`` until the episode ends (or
    ``max_steps`` steps), through the project's one episode loop (:func:`rgl_agent.rollout.run_episodes`).
    Actions come from ``policy.predict(obs, deterministic=...)``; with ``explain`` and a policy
    that has ``explain(observation)``, its output for every decision is kept as an
    :class:`Explanation`."""
    from ..rollout import run_episodes

    explanations: list[Explanation | None] = []
    infos: list[dict] = []
    can_explain = explain and callable(getattr(policy, "explain", None))

    def choose(slots, batch):
        actions, _ = policy.predict(batch, deterministic=deterministic)
        single = {k: v[0] for k, v in batch.items()}
        explanations.append(Explanation.from_explain(policy.explain(single)) if can_explain else None)
        return [int(a) if np.ndim(a) == 0 else a for a in actions]

    def observe(slot, env_, action, info):
        infos.append(dict(info))

    (rolled,) = run_episodes([env], [seed], choose, keep_obs=True, observe=observe, max_steps=max_steps)
    return Episode.from_rollout(rolled, infos, explanations)


def plot_trajectory(episode: Episode, config: CrowdNavConfig, every: int = 4, size: int = 600,
                    path: str | os.PathLike | None = None, title: str | None = None):
    """The paths of the robot and every human, with their positions drawn every ``every`` steps
    and labelled with the time in s (CrowdNav's trajectory view). Returns the Figure; with
    ``path`` it is also saved there."""
    require_matplotlib()
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle

    if every < 1:
        raise ValueError(f"every must be >= 1, got {every}")
    fig = Figure(figsize=(size / 100, size / 100), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    half = scene_extent(config)
    ax.set_xlim(-half, half)
    ax.set_ylim(-half, half)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    scenes = episode.scenes
    last = len(scenes) - 1
    marks = list(range(0, last + 1, every))
    if marks[-1] != last:  # the last position, replacing a mark too close to it for two labels
        if last - marks[-1] < max(1, every // 2) and len(marks) > 1:
            marks[-1] = last
        else:
            marks.append(last)
    robot = episode.robot_positions
    ax.plot(robot[:, 0], robot[:, 1], color="black", lw=1.0, zorder=3)
    humans = episode.human_positions
    index = scenes[0].human_index
    for n, j in enumerate(index):
        c = HUMAN_COLORS[int(j) % len(HUMAN_COLORS)]
        ax.plot(humans[:, n, 0], humans[:, n, 1], color=c, lw=0.8, zorder=2)
        ax.text(*(humans[0, n] + 0.25), str(int(j)), color=c, fontsize=9, weight="bold", clip_on=True)
    for t in marks:
        s = scenes[t]
        alpha = 0.35 + 0.65 * (t / max(last, 1))
        for n, j in enumerate(index):
            c = HUMAN_COLORS[int(j) % len(HUMAN_COLORS)]
            ax.add_patch(Circle(s.human_position[n], s.human_radius[n], facecolor="none", edgecolor=c, alpha=alpha,
                                lw=1.2))
            ax.text(*s.human_position[n], f"{s.time:.1f}", fontsize=6, ha="center", va="center", color=c, clip_on=True)
        ax.add_patch(Circle(s.robot_position[0], s.robot_radius[0], facecolor="gold", edgecolor="black", alpha=alpha,
                            zorder=4))
        ax.text(*s.robot_position[0], f"{s.time:.1f}", fontsize=6, ha="center", va="center", zorder=5, clip_on=True)
    ax.plot(*scenes[0].robot_goal[0], marker="*", color="red", markersize=14, zorder=5)
    t_end = scenes[-1].time
    ax.set_title(title or f"seed {episode.seed}: {episode.outcome} at t = {t_end:.2f} s (labels: time in s)",
                 fontsize=9)
    if path is not None:
        fig.savefig(path)
    return fig
