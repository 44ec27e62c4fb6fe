"""Frames with overlays: the env's scene picture plus what a policy returned for the decision.

:class:`FrameRenderer` makes fixed-size RGB frames (for videos): the scene on the left, the value
heatmap of the decision on the right. :func:`decision_figure` makes a still figure of one
decision with one heatmap per planning depth (the paper's Figure 3).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from crowdnav_env import CrowdNavConfig
from crowdnav_env.render import Scene, draw_scene, figure_to_array, require_matplotlib, scene_extent

from .overlays import (
    Explanation,
    HeatmapArtists,
    draw_attention,
    draw_predictions,
    draw_relation_graph,
    planned_robot_positions,
    value_heatmap,
)

__all__ = ["FrameRenderer", "draw_overlays", "decision_figure", "VALUE_KINDS"]

#: Which values a heatmap shows: the one-step scores of all 81 actions, or the d-step values of
#: the actions the search expanded (NaN elsewhere).
VALUE_KINDS = ("action", "planned")


def _new_figure(width_px: int, height_px: int, dpi: float = 100.0):
    require_matplotlib()
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_px / dpi, height_px / dpi), dpi=dpi)
    FigureCanvasAgg(fig)
    return fig


def draw_overlays(ax, scene: Scene, explanation: Explanation, config: CrowdNavConfig, relation: bool = True,
                  relation_key: str = "relation", attention: bool = True, predictions: bool = True,
                  max_width: float = 12.0) -> dict:
    """Draw the overlays of one decision over a scene already drawn in ``ax``. Returns the
    relation-graph edges drawn (``{"edges": [(i, j, strength, width)], "lines": LineCollection}``).

    The value network's relation with obstacle nodes ((N+1+O)^2, :attr:`Explanation.obstacles`
    set) is drawn with the robot's relations to the obstacle edges
    (:func:`~rgl_agent.viz.overlays.draw_relation_graph`); f_P's relation has no obstacle nodes."""
    out: dict = {"edges": [], "lines": None}
    a = getattr(explanation, relation_key) if relation else None
    if a is not None:
        obstacles = explanation.obstacles if relation_key == "relation" else None
        obstacle_mask = explanation.obstacle_mask if obstacles is not None else None
        out["lines"], out["edges"] = draw_relation_graph(ax, scene, a, max_width=max_width, obstacles=obstacles,
                                                         obstacle_mask=obstacle_mask)
    if attention and explanation.attention is not None:
        draw_attention(ax, scene, explanation.attention)
    if predictions:
        plan = planned_robot_positions(scene, explanation.plan_actions, config.kinematics, float(config.robot_v_pref),
                                       config.time_step)
        draw_predictions(ax, scene, explanation.predicted_humans, plan)
    return out


def _heatmap_values(explanation: Explanation, values: str) -> tuple[np.ndarray, np.ndarray | None]:
    if values not in VALUE_KINDS:
        raise ValueError(f"values must be one of {VALUE_KINDS}, got {values!r}")
    planned = explanation.planned_values
    expanded = None
    if planned is not None and np.isnan(planned).any():
        expanded = np.flatnonzero(np.isfinite(planned))
    if values == "planned" and planned is not None:
        return planned, expanded
    return explanation.action_values, expanded


def _exact_shape(frame: np.ndarray, shape: tuple[int, int, int]) -> np.ndarray:
    """Crop or edge-pad by the pixel a fractional dpi can gain or lose."""
    h, w = shape[:2]
    frame = frame[:h, :w]
    if frame.shape[:2] != (h, w):
        frame = np.pad(frame, ((0, h - frame.shape[0]), (0, w - frame.shape[1]), (0, 0)), mode="edge")
    return np.ascontiguousarray(frame)


class FrameRenderer:
    """RGB frames (uint8) of scenes with a policy's overlays.

    size: the height in pixels; frames are (size, 2 * size, 3) with the heatmap panel
    (``heatmap=True``), else (size, size, 3). values: ``"action"`` (one-step scores of all 81
    actions, ``explain()["action_values"]``) or ``"planned"`` (d-step values of the expanded
    actions). relation_key: ``"relation"`` (the value network's A) or ``"motion_relation"``
    (MP-RGL's f_P). A frame without an explanation shows the scene only (the heatmap panel
    says why). ``last_heatmap`` / ``last_edges`` hold what the last frame drew.
    """

    def __init__(self, config: CrowdNavConfig, size: int = 480, heatmap: bool = True, relation: bool = True,
                 attention: bool = True, predictions: bool = True, values: str = "action",
                 relation_key: str = "relation", max_width: float = 12.0) -> None:
        if values not in VALUE_KINDS:
            raise ValueError(f"values must be one of {VALUE_KINDS}, got {values!r}")
        self.config, self.size, self.heatmap = config, int(size), bool(heatmap)
        self.relation, self.attention, self.predictions = relation, attention, predictions
        self.values, self.relation_key, self.max_width = values, relation_key, max_width
        width = 2 * self.size if self.heatmap else self.size
        # the layout is that of a 480-pixel frame at 100 dpi, scaled: fonts grow with the frame
        self.fig = _new_figure(width, self.size, dpi=100.0 * self.size / 480)
        frac = self.size / width
        self.ax = self.fig.add_axes([0.12 * frac, 0.13, 0.84 * frac, 0.78])
        self.hax = self.cax = None
        if self.heatmap:
            self.hax = self.fig.add_axes([0.5 + 0.08 * frac, 0.12, 0.7 * frac, 0.7], projection="polar")
            self.cax = self.fig.add_axes([0.5 + 0.88 * frac, 0.15, 0.03 * frac, 0.64])
        self.extent = scene_extent(config)
        self._caption = self.fig.text(0.01, 0.01, "", fontsize=6, color="dimgrey", ha="left", va="bottom")
        self.last_heatmap: HeatmapArtists | None = None
        self.last_edges: list = []

    @property
    def frame_shape(self) -> tuple[int, int, int]:
        return (self.size, 2 * self.size if self.heatmap else self.size, 3)

    def _caption_for(self, e: Explanation | None) -> str:
        if e is None:
            return ""
        parts = []
        a = getattr(e, self.relation_key) if self.relation else None
        if a is not None:
            which = "f_V" if self.relation_key == "relation" else "f_P"
            parts.append(f"lines: relation A of {which}, width = strength (dark: robot row)")
            if self.relation_key == "relation" and e.obstacles is not None:
                parts.append("orange: robot row to obstacle edges (closest point)")
        if self.attention and e.attention is not None:
            parts.append("red: attention")
        if self.predictions and e.predicted_humans is not None:
            parts.append(f"purple: humans {len(e.predicted_humans)} step(s) ahead along the plan")
        if self.heatmap:
            parts.append("star: chosen action")
        if e.value is not None:
            parts.append(f"V(s) = {e.value:.3f}")
        return "; ".join(parts)

    def draw(self, scene: Scene, explanation: Explanation | None = None, title: str | None = None,
             note: str | None = None) -> np.ndarray:
        """The frame of ``scene`` with the overlays of ``explanation`` (None: no overlays)."""
        draw_scene(self.ax, scene, self.config, self.extent, title)
        self.last_heatmap, self.last_edges = None, []
        self._caption.set_text(self._caption_for(explanation))
        if explanation is not None:
            drawn = draw_overlays(self.ax, scene, explanation, self.config, self.relation, self.relation_key,
                                  self.attention, self.predictions, self.max_width)
            self.last_edges = drawn["edges"]
        if self.heatmap:
            if explanation is not None:
                values, expanded = _heatmap_values(explanation, self.values)
                label = "one-step values R + γV(s')" if self.values == "action" else "planned d-step values"
                self.last_heatmap = value_heatmap(
                    self.hax, values, explanation.action, self.config.kinematics, float(scene.robot_theta[0]),
                    float(self.config.robot_v_pref), expanded, title=label, colorbar_ax=self.cax,
                )
            else:
                self.hax.clear()
                self.hax.set_axis_off()
                self.cax.clear()
                self.cax.set_axis_off()
                self.hax.text(0.5, 0.5, note or "no decision", transform=self.hax.transAxes, ha="center", va="center")
        frame = _exact_shape(figure_to_array(self.fig), self.frame_shape)
        if self.heatmap and explanation is None:
            self.hax.set_axis_on()
            self.cax.set_axis_on()
        return frame


def decision_figure(scene: Scene, explanation: Explanation | None, config: CrowdNavConfig,
                    heatmaps: Sequence[tuple[str, np.ndarray, int | None]], size: int = 400, shared_scale: bool = False,
                    relation_key: str = "relation", zoom: float | None = None):
    """A figure of one decision: the scene with overlays, then one polar heatmap per entry of
    ``heatmaps`` = [(title, values (81,), chosen action), ...] (e.g. d = 1 and d = 2).
    ``shared_scale``: one colour scale for all heatmaps (else each its own, as in the paper).
    ``zoom``: show only the square of this half-width (m) around the robot.
    Returns the matplotlib Figure (save it with ``fig.savefig``) and the HeatmapArtists."""
    n = 1 + len(heatmaps)
    fig = _new_figure(int(size * (n + 0.25)), int(size * 1.15))
    grid = fig.add_gridspec(1, n, width_ratios=[1.25] + [1] * (n - 1))
    ax = fig.add_subplot(grid[0, 0])
    draw_scene(ax, scene, config, scene_extent(config))
    if explanation is not None:
        draw_overlays(ax, scene, explanation, config, relation_key=relation_key)
    if zoom is not None:
        cx, cy = scene.robot_position[0]
        ax.set_xlim(cx - zoom, cx + zoom)
        ax.set_ylim(cy - zoom, cy + zoom)
    vmin = vmax = None
    if shared_scale and heatmaps:
        allv = np.concatenate([np.asarray(v, dtype=np.float64) for _, v, _ in heatmaps])
        allv = allv[np.isfinite(allv)]
        vmin, vmax = float(allv.min()), float(allv.max())
    artists = []
    for k, (title, values, chosen) in enumerate(heatmaps):
        hax = fig.add_subplot(grid[0, k + 1], projection="polar")
        art = value_heatmap(hax, values, chosen, config.kinematics, float(scene.robot_theta[0]),
                            float(config.robot_v_pref), title=title, vmin=vmin, vmax=vmax)
        fig.colorbar(art.mesh, ax=hax, fraction=0.046, pad=0.1).ax.tick_params(labelsize=6)
        artists.append(art)
    fig.subplots_adjust(left=0.06, right=0.96, bottom=0.12, top=0.82, wspace=0.35)
    return fig, artists
