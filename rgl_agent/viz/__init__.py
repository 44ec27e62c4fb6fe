"""rgl_agent.viz: pictures of what the robot thinks (matplotlib and imageio, imported lazily).

- :class:`FrameRenderer`: frames of a scene with a policy's overlays (relation graph, SARL
  attention, predicted humans along the chosen plan, the 81-action value heatmap);
- :func:`run_episode`: an episode with the policy's ``explain()`` output for every decision;
- :func:`save_video`: MP4 (``pip install 'crowdnav-rgl[video]'``) or GIF;
- :func:`plot_trajectory`: positions every few steps with time labels;
- :func:`render_episode`, :func:`render_heatmap`: what ``crowdnav-render`` does.

Overlays are drawn only from what the policy returns (:meth:`PlanningPolicy.explain`) and is
handed to the renderer; the env's own ``rgb_array`` frames never show them.
"""

from .cli import CheckpointError, decision_values, load_for_render, main, make_env_for, render_episode, render_heatmap
from .episode import Episode, plot_trajectory, run_episode
from .frames import FrameRenderer, decision_figure, draw_overlays
from .overlays import (
    Explanation,
    HeatmapArtists,
    draw_attention,
    draw_predictions,
    draw_relation_graph,
    edge_widths,
    planned_robot_positions,
    relation_edges,
    value_heatmap,
)
from .video import has_mp4_encoder, save_video

__all__ = [
    "FrameRenderer",
    "Explanation",
    "HeatmapArtists",
    "Episode",
    "run_episode",
    "plot_trajectory",
    "save_video",
    "has_mp4_encoder",
    "render_episode",
    "render_heatmap",
    "decision_values",
    "decision_figure",
    "draw_overlays",
    "draw_relation_graph",
    "draw_attention",
    "draw_predictions",
    "planned_robot_positions",
    "relation_edges",
    "edge_widths",
    "value_heatmap",
    "load_for_render",
    "make_env_for",
    "CheckpointError",
    "main",
]
