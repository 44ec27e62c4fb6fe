"""Robot-centric features and the LM-SARL local map on hand-built scenes (known answers)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from rgl_agent.features import JOINT_DIM, LOCAL_MAP_DIM, local_map, robot_centric, robot_frame_features


def test_robot_centric_features_of_a_hand_built_pair():
    # robot at (1, 1) heading to the goal (1, 3): the frame's x axis is world +y.
    robot = torch.tensor([[1.0, 1.0, 0.5, 0.0, 0.3, 1.0, 3.0, 1.0, 0.7]])
    humans = torch.tensor([[[2.0, 1.0, 0.0, 1.0, 0.4]]])
    f = robot_centric(robot, humans)
    assert f.shape == (1, 1, JOINT_DIM)
    expected = [2.0, 1.0, 0.0, 0.3, 0.0, -0.5, 0.0, -1.0, 1.0, 0.0, 0.4, 1.0, 0.7]
    np.testing.assert_allclose(f[0, 0].numpy(), expected, atol=1e-6)


def test_unicycle_theta_feature_is_relative_to_the_goal_direction():
    robot = torch.tensor([[0.0, 0.0, 0.0, 0.0, 0.3, 0.0, 4.0, 1.0, 1.0]])
    self_f, _ = robot_frame_features(robot, torch.zeros(1, 1, 5), unicycle=True)
    assert self_f[0, 2].item() == pytest.approx(1.0 - math.pi / 2, abs=1e-6)
    self_f, _ = robot_frame_features(robot, torch.zeros(1, 1, 5), unicycle=False)
    assert self_f[0, 2].item() == 0.0


def test_features_are_batched_over_states_and_humans():
    g = torch.Generator().manual_seed(0)
    robot, humans = torch.randn(4, 9, generator=g), torch.randn(4, 3, 5, generator=g)
    batched = robot_centric(robot, humans)
    for b in range(4):
        for j in range(3):
            one = robot_centric(robot[b : b + 1], humans[b : b + 1, j : j + 1])
            torch.testing.assert_close(batched[b, j], one[0, 0])


def _scene():
    """Human 0 at the origin walking +y; its frame's x axis is world +y, y axis world -x."""
    humans = torch.tensor(
        [
            [0.0, 0.0, 0.0, 1.0, 0.3],  # 0: the map's owner
            [0.0, 0.5, 1.0, 0.0, 0.3],  # 1: 0.5 m ahead -> cell (ix 2, iy 2), v' = (0, -1)
            [-1.5, 0.2, 0.0, 2.0, 0.3],  # 2: x' = 0.2, y' = 1.5 -> cell (2, 3), v' = (2, 0)
            [-0.2, 0.9, 0.0, -1.0, 0.3],  # 3: x' = 0.9, y' = 0.2 -> cell (2, 2), v' = (-1, 0)
            [5.0, 5.0, 0.0, 0.0, 0.3],  # 4: outside every map
            [0.0, 0.6, 3.0, 3.0, 0.3],  # 5: padding (mask 0), must never count
        ]
    )[None]
    mask = torch.tensor([[1.0, 1.0, 1.0, 1.0, 1.0, 0.0]])
    return humans, mask


def test_local_map_cells_and_velocities():
    humans, mask = _scene()
    lm = local_map(humans, mask)
    assert lm.shape == (1, 6, LOCAL_MAP_DIM)
    grid = lm.view(1, 6, 3, 4, 4)[0, 0]  # [channel, iy, ix] of human 0
    occupancy = torch.zeros(4, 4)
    occupancy[2, 2] = occupancy[3, 2] = 1.0
    torch.testing.assert_close(grid[0], occupancy)
    vx, vy = torch.zeros(4, 4), torch.zeros(4, 4)
    vx[2, 2], vy[2, 2] = -0.5, -0.5  # mean of (0, -1) and (-1, 0)
    vx[3, 2], vy[3, 2] = 2.0, 0.0
    torch.testing.assert_close(grid[1], vx, atol=1e-6, rtol=0)
    torch.testing.assert_close(grid[2], vy, atol=1e-6, rtol=0)


def test_local_map_of_a_second_human_uses_its_own_frame():
    humans, mask = _scene()
    grid = local_map(humans, mask).view(1, 6, 3, 4, 4)[0, 1]  # human 1 walks +x: world frame
    # human 0 at (0, -0.5) relative -> cell (ix 2, iy 1), v' = (0, 1);
    # human 3 at (-0.2, 0.4) -> cell (ix 1, iy 2), v' = (0, -1); human 2 at (-1.5, -0.3) -> (0, 1)
    assert grid[0].sum().item() == 3.0
    assert grid[0, 1, 2] == 1.0 and grid[0, 2, 1] == 1.0 and grid[0, 1, 0] == 1.0
    assert grid[2, 1, 2].item() == pytest.approx(1.0) and grid[2, 2, 1].item() == pytest.approx(-1.0)
    assert grid[1, 1, 0].item() == pytest.approx(0.0, abs=1e-6) and grid[2, 1, 0].item() == pytest.approx(2.0)


def test_padded_humans_get_and_leave_no_trace_in_local_maps():
    humans, mask = _scene()
    lm = local_map(humans, mask)
    assert torch.all(lm[0, 5] == 0)
    lm_without = local_map(humans[:, :5], mask[:, :5])
    torch.testing.assert_close(lm[:, :5], lm_without)
