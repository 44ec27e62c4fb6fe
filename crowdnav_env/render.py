"""Frames of a scene (matplotlib, lazy): robot, humans with indices, goal, velocity arrows, clock,
and the discomfort zone. The env's frames never carry policy overlays."""

from __future__ import annotations

import numpy as np

from .config import CrowdNavConfig

__all__ = ["SceneRenderer", "require_matplotlib"]


def require_matplotlib():
    try:
        import matplotlib
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ImportError("rendering needs matplotlib: pip install 'crowdnav-rgl[render]'") from exc
    return matplotlib


class SceneRenderer:
    """Draws the simulator state into an RGB frame of ``size`` x ``size`` pixels (uint8, H x W x 3)."""

    def __init__(self, config: CrowdNavConfig, size: int = 480, interactive: bool = False) -> None:
        matplotlib = require_matplotlib()
        self.config = config
        self.interactive = interactive
        if interactive:
            import matplotlib.pyplot as plt

            self._plt = plt
            self.fig, self.ax = plt.subplots(figsize=(size / 100, size / 100), dpi=100)
        else:
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            self.fig = Figure(figsize=(size / 100, size / 100), dpi=100)
            FigureCanvasAgg(self.fig)
            self.ax = self.fig.add_subplot(1, 1, 1)
        del matplotlib
        half = (config.circle_radius + 1.5) if config.scenario == "circle_crossing" else config.square_width / 2 + 1.0
        self.extent = half

    def draw(self, sim) -> np.ndarray:
        from matplotlib.patches import Circle

        ax, cfg = self.ax, self.config
        ax.clear()
        ax.set_xlim(-self.extent, self.extent)
        ax.set_ylim(-self.extent, self.extent)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        robots, humans = sim.robots, sim.humans
        for j in range(len(humans)):
            p, v, r = humans.position[j], humans.velocity[j], humans.radius[j]
            ax.add_patch(Circle(p, r, facecolor="none", edgecolor="tab:blue", lw=1.5))
            ax.arrow(p[0], p[1], v[0], v[1], head_width=0.1, color="tab:blue", length_includes_head=True)
            ax.text(p[0], p[1], str(j), ha="center", va="center", fontsize=8, color="black")
        for i in range(len(robots)):
            p, v, r = robots.position[i], robots.velocity[i], robots.radius[i]
            color = "gold" if sim.robot_active[i] else "lightgrey"
            ax.add_patch(Circle(p, r + cfg.discomfort_dist, facecolor="none", edgecolor="orange", ls="--", lw=0.8))
            ax.add_patch(Circle(p, r, facecolor=color, edgecolor="black", lw=1.0))
            ax.arrow(p[0], p[1], v[0], v[1], head_width=0.1, color="black", length_includes_head=True)
            ax.plot(*robots.goal[i], marker="*", color="red", markersize=14)
        ax.set_title(f"t = {sim.time:.2f} s")
        self.fig.canvas.draw()
        frame = np.asarray(self.fig.canvas.buffer_rgba())[..., :3].copy()
        if self.interactive:
            self._plt.pause(0.001)
        return frame

    def close(self) -> None:
        if self.interactive:
            self._plt.close(self.fig)
