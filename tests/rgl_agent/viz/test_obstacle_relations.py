"""The relation-graph overlay with obstacle nodes: a value network with obstacle nodes returns an
(N+1+O)^2 relation matrix; the overlay draws the robot's relations to the obstacle nodes as edges to
each obstacle edge's closest point, only for the real edges within the network's sensing range, and
the human edges as before."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("matplotlib")

from crowdnav_env.render import Scene  # noqa: E402
from rgl_agent import make_policy  # noqa: E402
from rgl_agent.viz import Explanation, FrameRenderer, draw_overlays, relation_edges  # noqa: E402

SIZE = 160
WORLD = "CrowdObstacles-v0"
NORTH_FULL_SPEED = 1 + 5 * 4 + 4  # heading 4 (90 deg), the fastest of the 5 speeds


def _axes():
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(3, 3), dpi=50)
    FigureCanvasAgg(fig)
    return fig.add_subplot(1, 1, 1)


def _closest_point(p: np.ndarray, edge: np.ndarray) -> np.ndarray:
    """The point of the segment edge (4,) nearest to p (2,), by projection (written out here, so that
    the test does not check the overlay's geometry with itself)."""
    a, b = edge[:2], edge[2:]
    t = np.clip(np.dot(p - a, b - a) / max(np.dot(b - a, b - a), 1e-300), 0.0, 1.0)
    return a + t * (b - a)


@pytest.fixture(scope="module")
def decision():
    """(env config, scene, explanation, observation, obstacle range) of an obstacle-node MP-RGL-Multistep
    (untrained, seeded) a few steps into a seeded CrowdObstacles-v0 episode."""
    env = gym.make(WORLD)
    policy = make_policy("mp-rgl-multistep", env.observation_space, env.action_space, seed=1, obstacle_nodes=True)
    obs, info = env.reset(seed=2)
    for _ in range(4):
        obs, _, _, _, info = env.step(NORTH_FULL_SPEED)
    explanation = Explanation.from_explain(policy.explain(obs))
    config = env.unwrapped.config
    env.close()
    return config, Scene.from_observation(obs, info["time"]), explanation, obs, policy.obstacle_range


def test_explanation_of_an_obstacle_node_network_carries_the_observation_edges(decision):
    _, _, e, obs, _ = decision
    n, o = obs["humans"].shape[0], obs["obstacles"].shape[0]
    assert e.relation.shape == (n + 1 + o, n + 1 + o)
    np.testing.assert_array_equal(e.obstacles, obs["obstacles"])
    np.testing.assert_array_equal(e.obstacle_mask, obs["obstacle_mask"])


def test_frame_draws_the_robot_relations_to_the_obstacle_edges_in_range_at_their_closest_points(decision):
    config, scene, e, obs, obstacle_range = decision
    n = obs["humans"].shape[0]
    robot = np.asarray(obs["robot"][:2], dtype=np.float64)
    edges = np.asarray(obs["obstacles"], dtype=np.float64)
    in_range = {row for row in np.flatnonzero(obs["obstacle_mask"] > 0.5)
                if np.linalg.norm(robot - _closest_point(robot, edges[row])) <= obstacle_range}
    assert in_range and len(in_range) < int((obs["obstacle_mask"] > 0.5).sum())  # some edges near, some far

    renderer = FrameRenderer(config, size=SIZE)
    frame = renderer.draw(scene, e)
    drawn_obstacles = {j - (n + 1): s for i, j, s, _ in renderer.last_edges if j > n}
    assert set(drawn_obstacles) == in_range
    for row, strength in drawn_obstacles.items():
        assert strength == pytest.approx(float(e.relation[0, n + 1 + row]), abs=1e-7)
    drawn_humans = {j - 1 for i, j, _, _ in renderer.last_edges if i == 0 and j <= n}
    assert drawn_humans == set(scene.human_index.tolist())  # the human edges are still drawn
    # the robot row over the drawn nodes (and itself) is the whole row: nothing with weight is left out
    row_total = float(e.relation[0, 0]) + sum(s for i, j, s, _ in renderer.last_edges if i == 0)
    assert row_total == pytest.approx(1.0, abs=1e-5)

    # the segments: from the robot to the closest point of each obstacle edge drawn
    drawn = draw_overlays(_axes(), scene, e, config)
    segments = drawn["lines"].get_segments()
    for (i, j, _, _), seg in zip(drawn["edges"], segments):
        if j > n:
            np.testing.assert_allclose(seg[0], robot, atol=1e-12)
            np.testing.assert_allclose(seg[1], _closest_point(robot, edges[j - (n + 1)]), atol=1e-9)
    # the orange obstacle relations show in the frame: it differs from the same frame without them
    without = FrameRenderer(config, size=SIZE).draw(scene, Explanation(**{**e.__dict__, "obstacles": None,
                                                                          "obstacle_mask": None,
                                                                          "relation": e.relation[:n + 1, :n + 1]}))
    assert not np.array_equal(frame, without)


def test_relation_edges_with_obstacle_nodes_follow_the_robot_row():
    # robot, 2 human slots (slot 1 padding), 3 obstacle slots: row 0 real and in range, row 1 real and beyond
    # the sensing range (weight 0), row 2 padding
    a = np.array([
        [0.20, 0.30, 0.00, 0.50, 0.00, 0.00],
        [0.25, 0.25, 0.00, 0.50, 0.00, 0.00],
        [0.20, 0.20, 0.20, 0.40, 0.00, 0.00],
        [0.10, 0.60, 0.00, 0.30, 0.00, 0.00],
        [0.30, 0.30, 0.00, 0.40, 0.00, 0.00],
        [0.30, 0.30, 0.00, 0.40, 0.00, 0.00],
    ])
    edges = relation_edges(a, np.array([0]), obstacle_slots=3, obstacle_index=np.array([0, 1]))
    assert edges == [(0, 1, 0.30), (0, 3, 0.50)]
    assert relation_edges(a[:3, :3], np.array([0])) == [(0, 1, 0.30)]  # no obstacle nodes: as before
    with pytest.raises(ValueError, match="obstacle_slots must be an integer in \\[0, 5\\].*got 6"):
        relation_edges(a, np.array([0]), obstacle_slots=6)
    with pytest.raises(ValueError, match="obstacle row 3 is not among the relation matrix's 3 obstacle nodes"):
        relation_edges(a, np.array([0]), obstacle_slots=3, obstacle_index=np.array([3]))
    with pytest.raises(ValueError, match="has no node for human 2"):
        relation_edges(a, np.array([0, 2]), obstacle_slots=3)
