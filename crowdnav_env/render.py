"""Frames of a scene (matplotlib, lazy): robot, humans with indices, goal, velocity arrows, clock,
the discomfort zone and static obstacles. The env's frames never carry policy overlays.

A :class:`Scene` is a plain snapshot of what is drawn; it is built from the simulator
(:meth:`Scene.from_sim`, what the env's ``render()`` uses) or from an observation
(:meth:`Scene.from_observation`, what a tool driving the env through its public API uses).
:func:`draw_scene` draws one into any matplotlib axes, so that other packages (``rgl_agent.viz``)
can put overlays on top of exactly the same picture without the env knowing about them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .config import CrowdNavConfig

__all__ = ["Scene", "SceneRenderer", "draw_scene", "figure_to_array", "require_matplotlib", "scene_extent"]

ROBOT_COLOR = "gold"
HUMAN_COLOR = "tab:blue"
GOAL_COLOR = "red"
DISCOMFORT_COLOR = "orange"
OBSTACLE_COLOR = "dimgrey"


def require_matplotlib():
    try:
        import matplotlib
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ImportError("rendering needs matplotlib: pip install 'crowdnav-rgl[render]'") from exc
    return matplotlib


@dataclass(frozen=True)
class Scene:
    """What one frame shows. World frame, metres, m/s, seconds.

    robot_position (K, 2), robot_velocity (K, 2), robot_radius (K,), robot_goal (K, 2),
    robot_theta (K,), robot_active (K,) bool; human_position (N, 2), human_velocity (N, 2),
    human_radius (N,) for the real humans only, and human_index (N,) int: each one's row in the
    observation (the index shown on the human, and its node ``j + 1`` in a relation matrix);
    time: the clock in s. obstacles (M, 4): static obstacle edges x1, y1, x2, y2 in m (drawn as
    dark grey lines; empty in worlds without obstacles).
    """

    robot_position: np.ndarray
    robot_velocity: np.ndarray
    robot_radius: np.ndarray
    robot_goal: np.ndarray
    robot_theta: np.ndarray
    robot_active: np.ndarray
    human_position: np.ndarray
    human_velocity: np.ndarray
    human_radius: np.ndarray
    human_index: np.ndarray
    time: float
    obstacles: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))

    @classmethod
    def from_sim(cls, sim) -> Scene:
        """A copy of the simulator's current state (every human, indices 0..N-1)."""
        r, h = sim.robots, sim.humans
        return cls(
            r.position.copy(), r.velocity.copy(), r.radius.copy(), r.goal.copy(), r.theta.copy(),
            np.asarray(sim.robot_active, dtype=bool).copy(),
            h.position.copy(), h.velocity.copy(), h.radius.copy(), np.arange(len(h)), float(sim.time),
            np.asarray(getattr(sim, "obstacle_edges", np.zeros((0, 4))), dtype=np.float64).copy(),
        )

    @classmethod
    def from_observation(cls, observation: dict, time: float = 0.0) -> Scene:
        """From one observation of the Gymnasium env (robot (9,), humans (N, 5), mask (N,)):
        only the rows whose mask is set are drawn, labelled with their row index."""
        robot = np.asarray(observation["robot"], dtype=np.float64).reshape(-1, 9)
        humans = np.asarray(observation["humans"], dtype=np.float64)
        mask = np.asarray(observation["mask"]) > 0.5
        index = np.flatnonzero(mask)
        real = humans[index]
        edges = np.zeros((0, 4))
        if "obstacles" in observation:
            keep = np.asarray(observation["obstacle_mask"]) > 0.5
            edges = np.asarray(observation["obstacles"], dtype=np.float64)[keep]
        return cls(
            robot[:, 0:2].copy(), robot[:, 2:4].copy(), robot[:, 4].copy(), robot[:, 5:7].copy(), robot[:, 8].copy(),
            np.ones(robot.shape[0], dtype=bool),
            real[:, 0:2].copy(), real[:, 2:4].copy(), real[:, 4].copy(), index, float(time), edges,
        )


def scene_extent(config: CrowdNavConfig) -> float:
    """Half-width in m of the square view that holds the scenario."""
    if config.scenario == "circle_crossing":
        return config.circle_radius + 1.5
    if config.scenario == "square_crossing":
        return config.square_width / 2 + 1.0
    from .generators import resolve_generator

    return resolve_generator(config).extent(config, config.human_v_pref) + 0.5


def draw_scene(ax, scene: Scene, config: CrowdNavConfig, extent: float | None = None, title: str | None = None) -> None:
    """Draw ``scene`` into ``ax`` (cleared first): humans (blue circles with their index and
    velocity arrow), robots (gold discs, grey once they have left, with the dashed discomfort
    zone of radius r + ``discomfort_dist`` and a velocity arrow), goals (red stars) and the time."""
    from matplotlib.patches import Circle

    half = scene_extent(config) if extent is None else extent
    ax.clear()
    ax.set_xlim(-half, half)
    ax.set_ylim(-half, half)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    for x1, y1, x2, y2 in scene.obstacles.tolist():
        ax.plot([x1, x2], [y1, y2], color=OBSTACLE_COLOR, lw=2.5, solid_capstyle="round")
    for p, v, r, j in zip(scene.human_position, scene.human_velocity, scene.human_radius, scene.human_index):
        ax.add_patch(Circle(p, r, facecolor="none", edgecolor=HUMAN_COLOR, lw=1.5))
        ax.arrow(p[0], p[1], v[0], v[1], head_width=0.1, color=HUMAN_COLOR, length_includes_head=True)
        ax.text(p[0], p[1], str(int(j)), ha="center", va="center", fontsize=8, color="black")
    for p, v, r, g, active in zip(scene.robot_position, scene.robot_velocity, scene.robot_radius, scene.robot_goal,
                                  scene.robot_active):
        color = ROBOT_COLOR if active else "lightgrey"
        ax.add_patch(
            Circle(p, r + config.discomfort_dist, facecolor="none", edgecolor=DISCOMFORT_COLOR, ls="--", lw=0.8)
        )
        ax.add_patch(Circle(p, r, facecolor=color, edgecolor="black", lw=1.0))
        ax.arrow(p[0], p[1], v[0], v[1], head_width=0.1, color="black", length_includes_head=True)
        ax.plot(*g, marker="*", color=GOAL_COLOR, markersize=14)
    ax.set_title(f"t = {scene.time:.2f} s" if title is None else title)


def figure_to_array(fig) -> np.ndarray:
    """Draw ``fig`` and return its pixels, (H, W, 3) uint8."""
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()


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
        self.extent = scene_extent(config)

    def draw(self, sim) -> np.ndarray:
        """The frame of the simulator's current state."""
        return self.draw_scene(Scene.from_sim(sim))

    def draw_scene(self, scene: Scene) -> np.ndarray:
        """The frame of a :class:`Scene` (no overlays)."""
        draw_scene(self.ax, scene, self.config, self.extent)
        frame = figure_to_array(self.fig)
        if self.interactive:
            self._plt.pause(0.001)
        return frame

    def close(self) -> None:
        if self.interactive:
            self._plt.close(self.fig)


class SimRendering:
    """``render()``, ``close()`` and pickling for an env face that has ``sim``, ``config``,
    ``render_mode`` and ``_renderer`` (the Gymnasium and PettingZoo envs share this)."""

    def render(self):
        if self.render_mode is None:
            import gymnasium as gym

            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' when making the env")
            return None
        if self._renderer is None:
            self._renderer = SceneRenderer(self.config, interactive=self.render_mode == "human")
        frame = self._renderer.draw(self.sim)
        return frame if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_renderer"] = None  # figures do not pickle; a new one is made on demand
        return state
