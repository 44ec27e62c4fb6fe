"""The ORCA robot reads the observation's static obstacle edges (RVO2 obstacles)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

import crowdnav_env  # noqa: F401  (registers the ids)
from crowdnav_env import HumanSpec, RobotSpec, Scenario
from rgl_agent.policies import ORCAPolicy, obstacle_vertex_lists

# a closed wall across the robot's path: y = 0 from x = -6 to 6, the goal beyond it
WALL = Scenario(
    robots=(RobotSpec((0.0, -2.0), (0.0, 4.0), np.pi / 2),),
    humans=(HumanSpec((5.0, -5.0), (5.0, -4.0), 0.3, 1.0),),
    segments=(((-6.0, 0.0), (6.0, 0.0)),),
)


def _run(policy, env, keys, steps=40):
    """Greedy steps of ``policy`` seeing only ``keys``; returns the events and the smallest wall gap."""
    obs, _ = env.reset(options={"scenario": WALL})
    gaps, events = [], []
    for _ in range(steps):
        action, _ = policy.predict({k: obs[k] for k in keys}, deterministic=True)
        obs, _, terminated, truncated, info = env.step(action)
        gaps.append(info["min_dist_obstacles"])
        events.append(info.get("event"))
        if terminated or truncated:
            break
    return events, min(gaps)


@pytest.fixture()
def wall_env():
    env = gym.make("CrowdDoorway-v0", human_num=1, action_type="continuous")
    yield env
    env.close()


def test_orca_with_obstacles_stops_short_of_a_wall_it_would_hit_without_them(wall_env):
    full = ORCAPolicy(wall_env.observation_space, wall_env.action_space, config=wall_env.unwrapped.config)
    events, gap = _run(full, wall_env, list(wall_env.observation_space.spaces))
    assert "collision" not in events and gap > 0.0
    crowd_keys = ["robot", "humans", "mask"]
    blind_space = spaces.Dict({k: wall_env.observation_space[k] for k in crowd_keys})
    blind = ORCAPolicy(blind_space, wall_env.action_space, config=wall_env.unwrapped.config)
    events, gap = _run(blind, wall_env, crowd_keys)
    assert events[-1] == "collision" and gap < 0.0


def test_orca_safety_margin_keeps_a_larger_gap_to_the_wall(wall_env):
    cfg, keys = wall_env.unwrapped.config, list(wall_env.observation_space.spaces)
    gaps = [_run(ORCAPolicy(wall_env.observation_space, wall_env.action_space, config=cfg, safety_margin=m),
                 wall_env, keys)[1] for m in (0.0, 0.2)]
    # RVO2 stops the padded disc at the wall: the margin shows up in the gap (to within a few cm)
    assert gaps[1] > gaps[0] + 0.15


def test_obstacle_vertex_lists_makes_closed_chains_polygons_and_other_edges_segments():
    square = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]
    edges = [(*square[k], *square[(k + 1) % 4]) for k in range(4)]
    edges += [(2.0, 0.0, 2.0, 3.0), (2.0, 3.0, 4.0, 3.0), (0.0, 0.0, 0.0, 0.0)]  # an open chain, then padding
    mask = np.array([1, 1, 1, 1, 1, 1, 0], dtype=np.float32)
    out = obstacle_vertex_lists(np.array(edges), mask)
    assert out == [square, [(2.0, 0.0), (2.0, 3.0)], [(2.0, 3.0), (4.0, 3.0)]]


def test_obstacle_vertex_lists_refuses_a_mask_of_the_wrong_length():
    with pytest.raises(ValueError, match="obstacle_mask"):
        obstacle_vertex_lists(np.zeros((3, 4)), np.ones(2))


def test_orca_predict_names_missing_obstacle_keys(wall_env):
    policy = ORCAPolicy(wall_env.observation_space, wall_env.action_space, config=wall_env.unwrapped.config)
    obs, _ = wall_env.reset(options={"scenario": WALL})
    with pytest.raises(ValueError, match="obstacle"):
        policy.predict({k: obs[k] for k in ("robot", "humans", "mask")})
