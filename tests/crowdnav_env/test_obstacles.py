"""Static obstacles: solid for the robot in continuous time, avoided by ORCA humans, clear of spawns."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import crowdnav_env
from crowdnav_env import HumanSpec, RobotSpec, Scenario
from crowdnav_env.gym_env import CrowdNavEnv
from crowdnav_env.obstacle_geometry import path_clearance, point_segment_distance, points_clearance

UP = 1 + 4 * 5 + 4  # discrete index: 1 m/s along +y
WALL = (((-5.0, 1.0), (5.0, 1.0)),)


def test_robot_driven_straight_into_a_wall_collides_on_the_hand_computed_step():
    # Robot (r = 0.3) at y = 0 at 1 m/s towards the wall y = 1, dt = 0.25: its swept disc reaches
    # within 0.3 m of the wall when its centre passes y = 0.7, inside step 3 (y 0.5 -> 0.75).
    # Gaps over each step: 0.75 - 0.3 = 0.45, 0.5 - 0.3 = 0.2, then 0.25 - 0.3 = -0.05.
    env = CrowdNavEnv(scenario="doorway", human_num=0)
    env.reset(seed=0, options={"scenario": Scenario(robots=(RobotSpec((0, 0), (0, 4), np.pi / 2),), segments=WALL)})
    infos, rewards = [], []
    for _ in range(3):
        _, r, term, trunc, info = env.step(UP)
        infos.append(info)
        rewards.append(r)
    assert [i["event"] for i in infos] == ["none", "none", "collision"] and term and not trunc
    np.testing.assert_allclose([i["min_dist_obstacles"] for i in infos], [0.45, 0.2, -0.05], atol=1e-12)
    assert [i["min_dist"] for i in infos] == [i["min_dist_obstacles"] for i in infos]  # no humans: obstacles only
    assert rewards == [0.0, 0.0, -0.25]  # discomfort is about humans, not walls


def test_passing_through_a_thin_wall_inside_one_step_is_a_collision():
    # dt = 1 s at 1 m/s from y = 0 to y = 1 across the wall y = 0.5: both end points are 0.5 m
    # from the wall (0.2 m gap), but the path crosses it.
    env = CrowdNavEnv(scenario="doorway", human_num=0, time_step=1.0, action_type="continuous")
    wall = (((-5.0, 0.5), (5.0, 0.5)),)
    env.reset(seed=0, options={"scenario": Scenario(robots=(RobotSpec((0, 0), (0, 4), np.pi / 2),), segments=wall)})
    _, r, term, _, info = env.step(np.array([0.0, 1.0], np.float32))
    assert info["event"] == "collision" and term and r == -0.25
    assert info["min_dist_obstacles"] == pytest.approx(-0.3)


def test_path_clearance_matches_hand_geometry():
    edges = np.array([[0.0, 1.0, 2.0, 1.0]])
    assert path_clearance(np.array([-1.0, 0.0]), np.array([-1.0, 0.0]), 0.3, edges) == pytest.approx(np.sqrt(2) - 0.3)
    assert path_clearance(np.array([1.0, -1.0]), np.array([1.0, 0.5]), 0.1, edges) == pytest.approx(0.4)
    assert path_clearance(np.array([1.0, 0.0]), np.array([1.0, 2.0]), 0.1, edges) == pytest.approx(-0.1)
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    sq_edges = np.array([[*square[i], *square[(i + 1) % 4]] for i in range(4)])
    np.testing.assert_allclose(points_clearance(np.array([[0.5, 0.5], [2.0, 0.5]]), sq_edges, [square]), [-0.5, 1.0])
    np.testing.assert_allclose(point_segment_distance(np.array([[3.0, 1.0]]), edges), [[1.0]])


def _walk_at_wall(goal, steps=119):
    """A lone human from (0, -2) towards ``goal`` behind the wall y = 0, |x| <= 3; returns its
    positions and, per step, the smallest gap between its swept disc and the wall."""
    wall = (((-3.0, 0.0), (3.0, 0.0)),)
    humans = (HumanSpec((0.0, -2.0), goal, 0.3, 1.0),)
    s = Scenario(robots=(RobotSpec((5.0, -4.0), (5.0, 4.0), np.pi / 2),), humans=humans, segments=wall)
    env = CrowdNavEnv(scenario="doorway", human_num=1, action_type="continuous")
    env.reset(seed=0, options={"scenario": s})
    positions, gaps = [env.sim.humans.position[0].copy()], []
    for _ in range(steps):
        env.step(np.zeros(2, np.float32))
        p = env.sim.humans.position[0].copy()
        gaps.append(path_clearance(positions[-1], p, 0.3, env.sim.obstacle_edges))
        positions.append(p)
    return np.array(positions), np.array(gaps)


def test_human_walking_straight_at_a_wall_stops_at_it_and_never_crosses():
    positions, gaps = _walk_at_wall((0.0, 2.0))
    assert gaps.min() > -1e-6 and (positions[:, 1] < 0).all()
    # it came up to the wall: ORCA holds it off at its RVO2 radius 0.3 + 0.01 m
    assert positions[-1, 1] == pytest.approx(-0.31, abs=0.01)


def test_human_whose_goal_is_past_the_wall_end_is_deflected_around_it():
    positions, gaps = _walk_at_wall((3.5, 2.0))
    assert gaps.min() > -1e-6  # its swept disc never touches the wall
    np.testing.assert_allclose(positions[-1], [3.5, 2.0], atol=1e-3)  # it got there, round the end at x = 3
    crossing = np.flatnonzero((positions[:-1, 1] < 0) & (positions[1:, 1] >= 0))
    assert crossing.size == 1 and positions[crossing[0], 0] > 3.0 - 1e-9


OBSTACLE_IDS = ["CrowdCorridor-v0", "CrowdDoorway-v0", "CrowdObstacles-v0"]


@pytest.mark.parametrize("env_id", OBSTACLE_IDS)
def test_spawned_starts_and_goals_keep_the_clearance_from_obstacles(env_id):
    env = gym.make(env_id, randomize_attributes=True).unwrapped
    for seed in range(40):
        env.reset(seed=seed)
        sc = env.sim.scenario
        polys = [np.array(p) for p in sc.polygons]
        edges = sc.obstacle_segments()
        for h in sc.humans:
            d = points_clearance(np.array([h.start, h.goal]), edges, polys)
            assert d.min() >= h.radius + env.config.discomfort_dist, (seed, h)
        r = sc.robots[0]
        assert points_clearance(np.array([r.start, r.goal]), edges, polys).min() >= 0.3 + 0.2


@pytest.mark.parametrize("env_id", sorted(crowdnav_env.ENV_IDS))
def test_obstacle_keys_appear_only_in_worlds_with_obstacles(env_id):
    env = gym.make(env_id).unwrapped
    obs, _ = env.reset(seed=2)
    if env_id in OBSTACLE_IDS:
        assert set(obs) == {"robot", "humans", "mask", "obstacles", "obstacle_mask"}
        m = int(obs["obstacle_mask"].sum())
        np.testing.assert_array_equal(obs["obstacles"][:m], env.sim.obstacle_edges.astype(np.float32))
        assert not obs["obstacles"][m:].any() and obs["obstacle_mask"][:m].all()
    else:
        assert set(obs) == {"robot", "humans", "mask"} and set(env.observation_space.spaces) == set(obs)


def test_obstacle_field_draws_three_to_six_convex_obstacles_of_the_given_size():
    env = gym.make("CrowdObstacles-v0").unwrapped
    counts = set()
    for seed in range(30):
        env.reset(seed=seed)
        sc = env.sim.scenario
        counts.add(len(sc.polygons))
        for poly in sc.polygons:
            p = np.array(poly)
            diameter = 2 * np.hypot(*(p - p.mean(axis=0)).T).max()
            assert 0.3 - 1e-9 <= diameter <= 1.0 + 1e-9
    assert counts <= {3, 4, 5, 6} and len(counts) >= 3
