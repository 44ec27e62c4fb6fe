"""The batched swept-disc geometry (``paths_clearance``) against the per-path ``path_clearance`` the env
steps with: the same number bit for bit, padding edges left out; ``segment_offsets`` on arrays."""

from __future__ import annotations

import numpy as np

from crowdnav_env.obstacle_geometry import path_clearance, paths_clearance, point_segment_distance, segment_offsets


def test_paths_clearance_equals_path_clearance_bit_for_bit_per_path():
    rng = np.random.default_rng(0)
    edges = rng.normal(0.0, 2.0, (3, 7, 4))  # 3 nodes with their own edges
    edges[0, 0, 2:] = edges[0, 0, :2]  # a zero-length edge
    start = rng.normal(0.0, 2.0, (3, 2))
    end = start[:, None, :] + rng.normal(0.0, 0.4, (3, 9, 2))  # 9 candidate steps per node
    end[1, 0] = start[1]  # a step that stays put
    radius = np.array([0.3, 0.2, 0.5])
    real = rng.random((3, 7)) < 0.7
    real[2] = False  # a node whose edges are all padding
    got = paths_clearance(start[:, None, :], end, radius[:, None], edges[:, None], real[:, None])
    assert got.shape == (3, 9)
    for m in range(3):
        for k in range(9):
            assert got[m, k] == path_clearance(start[m], end[m, k], radius[m], edges[m][real[m]])
    assert np.all(np.isinf(got[2]))


def test_paths_clearance_is_negative_for_a_step_through_a_thin_wall():
    wall = np.array([[[0.0, -1.0, 0.0, 1.0]]])
    gap = paths_clearance(np.array([[-0.5, 0.0]]), np.array([[0.5, 0.0]]), np.array([0.1]), wall)
    assert gap.shape == (1,) and gap[0] == -0.1  # crossing: distance 0 minus the radius


def test_segment_offsets_point_from_the_closest_point_of_each_edge():
    points, edges = np.array([[0.0, 2.0], [3.0, 0.0]]), np.array([[-1.0, 0.0, 1.0, 0.0]])
    off = segment_offsets(points[:, None, :], edges[None])
    np.testing.assert_array_equal(off[:, 0], [[0.0, 2.0], [2.0, 0.0]])  # above the middle; past the end (1, 0)
    np.testing.assert_array_equal(np.hypot(off[..., 0], off[..., 1]), point_segment_distance(points, edges))
