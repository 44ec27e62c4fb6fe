"""Overlays of a policy's decision on a scene, drawn from what the policy *returns*
(:meth:`rgl_agent.PlanningPolicy.explain`), never from attributes of the policy or the env.

- :func:`draw_relation_graph`: the relation matrix A as edges whose width is the relation
  strength (robot row A[0, j + 1]; human pairs the mean of A[i, j] and A[j, i]; with obstacle
  nodes, the robot row's obstacle entries as edges to each obstacle edge's closest point);
- :func:`draw_attention`: SARL attention weights on the humans;
- :func:`draw_predictions`: predicted human positions along the chosen plan, and the robot's
  planned positions;
- :func:`value_heatmap`: the 81 action values as a polar plot (16 headings x 5 speeds, the stop
  action as a separate centre disc, the chosen action marked with a red star).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from crowdnav_env.kinematics import (
    N_ACTIONS,
    N_HEADINGS,
    N_SPEEDS,
    action_table,
    action_to_velocity,
    heading_samples,
    speed_samples,
)
from crowdnav_env.obstacle_geometry import segment_offsets
from crowdnav_env.render import Scene

__all__ = [
    "Explanation",
    "relation_edges",
    "edge_widths",
    "draw_relation_graph",
    "draw_attention",
    "draw_predictions",
    "planned_robot_positions",
    "value_heatmap",
    "HeatmapArtists",
    "RELATION_COLOR",
]

RELATION_COLOR = "tab:blue"
HUMAN_RELATION_COLOR = "tab:cyan"
#: RGBA of the robot's relations to obstacle nodes (the robot row's human edges are dark blue)
OBSTACLE_RELATION_RGBA = (0.85, 0.4, 0.05, 0.75)
PREDICTION_COLOR = "tab:purple"
PLAN_COLOR = "darkgoldenrod"


@dataclass
class Explanation:
    """One decision of a policy, as :meth:`PlanningPolicy.explain` returns it (one row of it).

    action: the chosen action index. action_values (81,): one-step scores R + gamma V(s') of
    every action. planned_values (81,): d-step values of the expanded actions (NaN elsewhere), or
    None. plan_actions (d,): action indices of the chosen plan. predicted_humans (d, N, 5):
    predicted human states after each step of the plan. relation (N+1, N+1): A of the value
    network (node 0 the robot, node j+1 observation row j), or None; with obstacle nodes
    (N+1+O, N+1+O), node N+1+e the observation's edge row e. attention (N,): SARL
    weights, or None. motion_relation (N+1, N+1): A of MP-RGL's motion network f_P, or None.
    value: V(s) of the current state, or None. obstacles (O, 4), obstacle_mask (O,): the
    observation's edges (x1, y1, x2, y2 in m) that the relation's obstacle nodes stand for, or None
    (no obstacle nodes).
    """

    action: int
    action_values: np.ndarray
    planned_values: np.ndarray | None = None
    plan_actions: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    predicted_humans: np.ndarray | None = None
    relation: np.ndarray | None = None
    attention: np.ndarray | None = None
    motion_relation: np.ndarray | None = None
    value: float | None = None
    obstacles: np.ndarray | None = None
    obstacle_mask: np.ndarray | None = None

    @classmethod
    def from_explain(cls, out: dict[str, Any], index: int = 0) -> "Explanation":
        """From the dict of ``policy.explain(observation)``: batched (B first, row ``index`` is
        taken) or already a single decision."""
        values = np.asarray(out["action_values"])
        batched = values.ndim == 2
        if values.shape[-1] != N_ACTIONS:
            raise ValueError(f"action_values must have {N_ACTIONS} entries per decision, got shape {values.shape}")

        def row(key: str):
            if key not in out or out[key] is None:
                return None
            a = np.asarray(out[key])
            return a[index] if batched else a

        value = row("value")
        return cls(
            action=int(row("action")),
            action_values=np.asarray(row("action_values"), dtype=np.float64),
            planned_values=(None if row("planned_values") is None
                            else np.asarray(row("planned_values"), dtype=np.float64)),
            plan_actions=np.asarray(row("plan_actions") if row("plan_actions") is not None
                                    else [int(row("action"))]).astype(np.int64),
            predicted_humans=row("predicted_humans"),
            relation=row("relation"),
            attention=row("attention"),
            motion_relation=row("motion_relation"),
            value=None if value is None else float(value),
            obstacles=row("obstacles"),
            obstacle_mask=row("obstacle_mask"),
        )


# ---------------------------------------------------------------------- relation graph
def relation_edges(relation: np.ndarray, human_index: np.ndarray, human_pairs: bool = True,
                   obstacle_slots: int = 0, obstacle_index: np.ndarray | None = None) -> list[tuple[int, int, float]]:
    """Edges (node i, node j, strength) of a relation matrix A (N+1, N+1) between the robot
    (node 0) and the real humans (nodes ``human_index + 1``): robot edges with strength
    A[0, j] (the robot's row, what its value is computed from), then, with ``human_pairs``,
    every pair of humans with strength (A[i, j] + A[j, i]) / 2. Self-relations are left out.

    With obstacle nodes A is (N+1+O, N+1+O), ``obstacle_slots`` = O its last nodes (node N+1+e:
    the observation's edge row e) and ``obstacle_index`` the rows of the real edges (None: all O):
    robot edges (0, N+1+e, A[0, N+1+e]) follow, last, for each of them that is a node of the
    robot's graph, A[0, N+1+e] > 0 (an edge beyond the network's sensing range is masked out of
    the softmax: its weight is exactly 0). Relations of humans and obstacles among each other are
    not edges here: the value reads the robot's row, and a human-obstacle pair has no one point of
    the obstacle edge to draw it to."""
    a = np.asarray(relation, dtype=np.float64)
    if a.ndim != 2 or a.shape[0] != a.shape[1]:
        raise ValueError(f"relation must be a square (N+1, N+1) matrix, got shape {a.shape}")
    if (isinstance(obstacle_slots, bool) or not isinstance(obstacle_slots, (int, np.integer))
            or not 0 <= obstacle_slots < a.shape[0]):
        raise ValueError(f"obstacle_slots must be an integer in [0, {a.shape[0] - 1}] for a relation matrix of "
                         f"shape {a.shape}, got {obstacle_slots!r}")
    people = a.shape[0] - int(obstacle_slots)  # the robot and the human slots
    nodes = [int(j) + 1 for j in np.asarray(human_index).tolist()]
    if nodes and max(nodes) >= people:
        raise ValueError(f"relation matrix of shape {a.shape} with {obstacle_slots} obstacle nodes has no node for "
                         f"human {max(nodes) - 1}")
    rows = list(range(int(obstacle_slots))) if obstacle_index is None else np.asarray(obstacle_index).tolist()
    for e in rows:
        if not 0 <= int(e) < obstacle_slots:
            raise ValueError(f"obstacle row {e} is not among the relation matrix's {obstacle_slots} obstacle nodes")
    edges = [(0, j, float(a[0, j])) for j in nodes]
    if human_pairs:
        for x, i in enumerate(nodes):
            for j in nodes[x + 1 :]:
                edges.append((i, j, 0.5 * float(a[i, j] + a[j, i])))
    edges += [(0, people + int(e), float(a[0, people + int(e)])) for e in rows if a[0, people + int(e)] > 0.0]
    return edges


def edge_widths(strengths: np.ndarray, max_width: float = 12.0) -> np.ndarray:
    """Line widths (points) for relation strengths in [0, 1]: ``max_width * strength``, the same
    absolute scale in every frame (a robot row sums to 1, so uniform relations over 5 humans are
    about 2 pt wide at the default). Strictly increasing; strength 0 gives width 0."""
    s = np.clip(np.asarray(strengths, dtype=np.float64), 0.0, 1.0)
    return max_width * s


def _node_positions(scene: Scene, obstacles: np.ndarray | None = None, people: int = 0) -> dict[int, np.ndarray]:
    """Where each node is drawn (m): the robot, the real humans, and with ``obstacles`` (O, 4) the
    obstacle node of edge row e (node ``people + e``) at that edge's closest point to the robot."""
    robot = scene.robot_position[0]
    pos = {0: robot}
    for p, j in zip(scene.human_position, scene.human_index):
        pos[int(j) + 1] = p
    if obstacles is not None and len(obstacles):
        closest = robot[None] - segment_offsets(robot[None], obstacles)  # (O, 2)
        for e, c in enumerate(closest):
            pos[people + e] = c
    return pos


def draw_relation_graph(ax, scene: Scene, relation: np.ndarray, max_width: float = 12.0, human_pairs: bool = True,
                        min_strength: float = 0.0, obstacles: np.ndarray | None = None,
                        obstacle_mask: np.ndarray | None = None):
    """Draw A over ``scene`` as straight edges whose width is :func:`edge_widths` of the strengths
    of :func:`relation_edges` (robot edges blue, human pairs cyan). Edges weaker than
    ``min_strength`` are left out. With obstacle nodes, ``obstacles`` (O, 4) and ``obstacle_mask``
    (O,) are the observation's edges (:attr:`Explanation.obstacles`), A's last O nodes: the robot's
    relation to each obstacle node of its graph is an orange edge from the robot to the closest
    point of that obstacle edge (where the node's features place it: cx', cy' in the robot's
    frame). Returns (LineCollection or None, the drawn edges as (i, j, strength, width))."""
    from matplotlib.collections import LineCollection

    slots, index = 0, None
    if obstacles is not None:
        obstacles = np.asarray(obstacles, dtype=np.float64).reshape(-1, 4)
        slots = obstacles.shape[0]
        index = None if obstacle_mask is None else np.flatnonzero(np.asarray(obstacle_mask) > 0.5)
    edges = [e for e in relation_edges(relation, scene.human_index, human_pairs, slots, index) if e[2] >= min_strength]
    if not edges:
        return None, []
    widths = edge_widths(np.array([e[2] for e in edges]), max_width)
    people = np.shape(relation)[0] - slots
    pos = _node_positions(scene, obstacles, people)
    segments = [np.stack([pos[i], pos[j]]) for i, j, _ in edges]
    colors = [OBSTACLE_RELATION_RGBA if j >= people else (0.12, 0.35, 0.75, 0.75) if i == 0
              else (0.3, 0.7, 0.85, 0.4) for i, j, _ in edges]
    lc = LineCollection(segments, linewidths=widths, colors=colors, zorder=1, capstyle="round")
    ax.add_collection(lc)
    return lc, [(i, j, s, float(w)) for (i, j, s), w in zip(edges, widths)]


def draw_attention(ax, scene: Scene, attention: np.ndarray):
    """SARL attention: each real human filled red with opacity proportional to its weight (the
    largest fully), and the weight written above it. Returns the text artists."""
    from matplotlib.patches import Circle

    w = np.asarray(attention, dtype=np.float64)
    top = max(float(w[scene.human_index].max()) if len(scene.human_index) else 0.0, 1e-12)
    texts = []
    for p, r, j in zip(scene.human_position, scene.human_radius, scene.human_index):
        a = float(w[int(j)])
        ax.add_patch(Circle(p, r, facecolor="tab:red", alpha=0.6 * a / top, edgecolor="none", zorder=0))
        texts.append(ax.text(p[0], p[1] + r + 0.08, f"{a:.2f}", ha="center", va="bottom", fontsize=7, color="tab:red"))
    return texts


def planned_robot_positions(scene: Scene, plan_actions: np.ndarray, kinematics: str, v_pref: float,
                            time_step: float) -> np.ndarray:
    """The robot's positions (d, 2) after each action of the plan (the env's kinematics)."""
    table = action_table(kinematics, v_pref)
    p = scene.robot_position[0].astype(np.float64).copy()
    theta = np.float64(scene.robot_theta[0])
    out = []
    for a in np.asarray(plan_actions).tolist():
        vel, theta = action_to_velocity(kinematics, table[int(a)], theta, np.float64(v_pref))
        p = p + vel * time_step
        out.append(p)
    return np.array(out).reshape(-1, 2)


def draw_predictions(ax, scene: Scene, predicted_humans: np.ndarray | None, robot_plan: np.ndarray | None = None):
    """Predicted human positions along the chosen plan (Figure 1 of the paper: smaller and
    fainter circles further ahead, dashed lines from the current position), and the robot's
    planned positions. predicted_humans (d, N, 5) by observation row; robot_plan (d, 2)."""
    from matplotlib.patches import Circle

    if predicted_humans is not None and len(predicted_humans):
        pred = np.asarray(predicted_humans, dtype=np.float64)
        d = pred.shape[0]
        for p, r, j in zip(scene.human_position, scene.human_radius, scene.human_index):
            path = np.concatenate([p[None], pred[:, int(j), 0:2]])
            ax.plot(path[:, 0], path[:, 1], ls="--", lw=0.8, color=PREDICTION_COLOR, zorder=2)
            for k in range(d):
                scale = 1.0 - 0.25 * (k + 1) / d
                ax.add_patch(Circle(path[k + 1], r * scale, facecolor=PREDICTION_COLOR,
                                    alpha=0.35 - 0.15 * k / max(d, 1), edgecolor=PREDICTION_COLOR, lw=0.6, zorder=2))
    if robot_plan is not None and len(robot_plan):
        path = np.concatenate([scene.robot_position[:1], np.asarray(robot_plan)])
        ax.plot(path[:, 0], path[:, 1], ls=":", marker="o", markersize=3, lw=1.2, color=PLAN_COLOR, zorder=3)


# ---------------------------------------------------------------------- value heatmap
@dataclass
class HeatmapArtists:
    """What :func:`value_heatmap` drew. grid (16, 5): the value of heading h, speed s (action
    1 + 5 h + s), exactly the cells of ``mesh``; stop_value: the value of action 0, the colour of
    ``stop``; norm, cmap: the colour scale; chosen: the marked action (or None)."""

    mesh: Any
    stop: Any
    grid: np.ndarray
    stop_value: float
    norm: Any
    cmap: Any
    chosen: int | None
    marker: Any = None


def _heading_centres(kinematics: str, robot_theta: float) -> tuple[np.ndarray, float]:
    h = heading_samples(kinematics)
    if kinematics == "holonomic":
        return h, 2.0 * math.pi / N_HEADINGS
    return h + robot_theta, float(h[1] - h[0])


def value_heatmap(ax, values: np.ndarray, chosen: int | None = None, kinematics: str = "holonomic",
                  robot_theta: float = math.pi / 2, v_pref: float = 1.0, expanded: np.ndarray | None = None,
                  cmap: str = "viridis", vmin: float | None = None, vmax: float | None = None,
                  title: str | None = None, colorbar_ax=None) -> HeatmapArtists:
    """Draw 81 action values into the polar axes ``ax``.

    Angle: the heading of the action in the world frame (holonomic: heading h * 22.5 deg; unicycle:
    the robot's heading plus the heading change). Radius: one ring per speed number (0.13 m/s
    inside ... v_pref outside, the speeds are the tick labels); the stop action (index 0) is the
    centre disc. NaN values (actions a depth-d search did not expand) are left blank. ``chosen``
    is marked with a red star (as in the paper's Figure 3); ``expanded`` (action indices) with
    white rings. ``colorbar_ax``: axes to draw the colour bar into.
    """
    import matplotlib
    from matplotlib.colors import Normalize

    v = np.asarray(values, dtype=np.float64).reshape(-1)
    if v.shape != (N_ACTIONS,):
        raise ValueError(f"values must have {N_ACTIONS} entries, got shape {np.shape(values)}")
    if getattr(ax, "name", "") != "polar":
        raise ValueError("value_heatmap draws into polar axes: add_subplot(..., projection='polar')")
    finite = v[np.isfinite(v)]
    lo = float(finite.min()) if vmin is None and finite.size else (0.0 if vmin is None else vmin)
    hi = float(finite.max()) if vmax is None and finite.size else (1.0 if vmax is None else vmax)
    if hi <= lo:
        hi = lo + 1e-9
    norm = Normalize(lo, hi)
    cm = matplotlib.colormaps[cmap].with_extremes(bad="white")
    centres, step = _heading_centres(kinematics, robot_theta)
    theta_edges = np.concatenate([centres - step / 2, centres[-1:] + step / 2])
    r_edges = np.arange(1, N_SPEEDS + 2, dtype=np.float64)  # ring s spans [1 + s, 2 + s]
    T, R = np.meshgrid(theta_edges, r_edges, indexing="ij")  # (17, 6)
    grid = v[1:].reshape(N_HEADINGS, N_SPEEDS).copy()  # heading-major, as the action table
    ax.clear()
    mesh = ax.pcolormesh(T, R, np.ma.masked_invalid(grid), cmap=cm, norm=norm, shading="flat",
                         edgecolors="face", linewidth=0.2)
    circle = np.linspace(0, 2 * math.pi, 97)
    stop_color = cm(norm(v[0])) if np.isfinite(v[0]) else "white"
    (stop,) = ax.fill(circle, np.ones_like(circle), color=stop_color, edgecolor="grey", lw=0.5)
    ax.text(0, 0, "stop", ha="center", va="center", fontsize=6,
            color="white" if np.isfinite(v[0]) and norm(v[0]) < 0.5 else "black")
    ax.set_ylim(0, N_SPEEDS + 1)
    ax.set_yticks(np.arange(N_SPEEDS) + 1.5)
    ax.set_yticklabels([f"{s:.2f}" for s in speed_samples(v_pref)], fontsize=6)
    for label in ax.get_yticklabels():  # readable on any cell colour
        label.set_bbox(dict(facecolor="white", alpha=0.6, edgecolor="none", pad=0.6))
    ax.set_rlabel_position(100)
    ax.tick_params(axis="x", labelsize=7)
    ax.grid(False)

    def where(a: int) -> tuple[float, float]:
        if a == 0:
            return 0.0, 0.0
        h, s = divmod(a - 1, N_SPEEDS)
        return float(centres[h]), 1.5 + s

    if expanded is not None:
        pts = [where(int(a)) for a in np.asarray(expanded).tolist()]
        if pts:
            ax.scatter(*zip(*pts), s=40, facecolors="none", edgecolors="white", linewidths=1.2, zorder=4)
    marker = None
    if chosen is not None:
        t, r = where(int(chosen))
        (marker,) = ax.plot([t], [r], marker="*", color="red", markersize=12, markeredgecolor="white", zorder=5)
    if title:
        ax.set_title(title, fontsize=9, pad=12)
    if colorbar_ax is not None:
        colorbar_ax.clear()
        ax.figure.colorbar(mesh, cax=colorbar_ax)
        colorbar_ax.tick_params(labelsize=6)
    return HeatmapArtists(mesh, stop, grid, float(v[0]), norm, cm, None if chosen is None else int(chosen), marker)
