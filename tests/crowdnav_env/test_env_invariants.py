"""Invariants over many seeds: spawn clearance, human speed limits, (in)visibility, finiteness."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from crowdnav_env import CrowdNavConfig
from crowdnav_env.gym_env import CrowdNavEnv
from crowdnav_env.scenarios import spawn


def pair_gaps(points: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Distance minus (r_i + r_j + 0.2) over all pairs i < j."""
    out = []
    for i, j in itertools.combinations(range(len(radii)), 2):
        out.append(np.hypot(*(points[i] - points[j])) - radii[i] - radii[j] - 0.2)
    return np.array(out)


@pytest.mark.parametrize("randomize", [False, True])
def test_circle_spawn_keeps_clearance(randomize):
    cfg = CrowdNavConfig(human_num=10, randomize_attributes=randomize)
    for seed in range(200):
        robots, humans = spawn(cfg, np.random.default_rng(seed))
        starts = np.concatenate([robots.position, humans.position])
        goals = np.concatenate([robots.goal, humans.goal])
        radii = np.concatenate([robots.radius, humans.radius])
        # Circle crossing: each start and goal clears every other agent's start and goal.
        for i, j in itertools.combinations(range(len(radii)), 2):
            need = radii[i] + radii[j] + 0.2
            for a, b in ((starts[i], starts[j]), (starts[i], goals[j]), (goals[i], starts[j]), (goals[i], goals[j])):
                assert np.hypot(*(a - b)) >= need
        np.testing.assert_allclose(humans.goal, -humans.position)
        noise = np.abs(np.hypot(humans.position[:, 0], humans.position[:, 1]) - 4.0)
        assert np.all(noise <= 0.5 * np.sqrt(2) * humans.v_pref + 1e-12)
        if randomize:
            assert np.all((humans.v_pref >= 0.5) & (humans.v_pref <= 1.5))
            assert np.all((humans.radius >= 0.3) & (humans.radius <= 0.5))


def test_square_spawn_keeps_clearance_and_crosses():
    cfg = CrowdNavConfig(scenario="square_crossing", human_num=10)
    for seed in range(200):
        robots, humans = spawn(cfg, np.random.default_rng(seed))
        radii = np.concatenate([robots.radius, humans.radius])
        assert pair_gaps(np.concatenate([robots.position, humans.position]), radii).min() >= 0
        assert pair_gaps(np.concatenate([robots.goal, humans.goal]), radii).min() >= 0
        # start and goal on opposite halves, inside the square
        assert np.all(humans.position[:, 0] * humans.goal[:, 0] <= 0)
        assert np.all(np.abs(humans.position) <= 10.0) and np.all(np.abs(humans.goal) <= 10.0)


@pytest.mark.parametrize(
    "kwargs", [{}, {"randomize_attributes": True}, {"human_policy": "orca_decentralized", "robot_visible": True}]
)
def test_humans_never_exceed_their_v_pref(kwargs):
    env = CrowdNavEnv(human_num=10, **kwargs)
    rng = np.random.default_rng(0)
    for seed in range(5):
        env.reset(seed=seed)
        done = False
        while not done:
            obs, r, term, trunc, info = env.step(int(rng.integers(81)))
            speed = np.hypot(env.sim.humans.velocity[:, 0], env.sim.humans.velocity[:, 1])
            # RVO2's single-precision overshoot (up to ~1e-4 relative) is capped by the env,
            # down to float32 rounding (SPEED_TOLERANCE)
            assert np.all(speed <= env.sim.humans.v_pref * (1 + 1e-6) + 1e-12)
            assert all(np.all(np.isfinite(v)) for v in obs.values()) and np.isfinite(r)
            done = term or trunc


def human_tracks(env: CrowdNavEnv, seed: int, actions) -> np.ndarray:
    env.reset(seed=seed)
    track = []
    for a in actions:
        env.step(a)
        track.append(env.sim.humans.position.copy())
        if env._done:
            break
    return np.array(track)


def test_invisible_humans_ignore_the_robot():
    # Two very different robot behaviours; only steps where both episodes still run are compared.
    env = CrowdNavEnv()
    for seed in range(5):
        a = human_tracks(env, seed, [0] * 120)
        b = human_tracks(env, seed, [1 + 4 * 5 + 4] * 120)
        n = min(len(a), len(b))
        np.testing.assert_array_equal(a[:n], b[:n])


def test_visible_humans_react_to_the_robot():
    env = CrowdNavEnv(robot_visible=True)
    differs = 0
    for seed in range(5):
        a = human_tracks(env, seed, [0] * 120)
        b = human_tracks(env, seed, [1 + 4 * 5 + 4] * 120)
        n = min(len(a), len(b))
        differs += not np.array_equal(a[:n], b[:n])
    assert differs >= 4


def test_humans_reach_goals_and_stop_without_nonstop():
    env = CrowdNavEnv(human_num=3, time_limit=60.0)
    env.reset(seed=0)
    env.sim.robots.position[0] = (50.0, 50.0)  # out of the way
    env.sim.robots.goal[0] = (80.0, 80.0)
    for _ in range(200):
        env.step(0)
    gap = np.hypot(*(env.sim.humans.position - env.sim.humans.goal).T)
    assert np.all(gap < 0.3)


def test_nonstop_humans_respawn_with_new_goals():
    env = CrowdNavEnv(human_num=3, time_limit=60.0, nonstop_human=True)
    env.reset(seed=0)
    env.sim.robots.position[0] = (50.0, 50.0)
    env.sim.robots.goal[0] = (80.0, 80.0)
    first_goals = env.sim.humans.goal.copy()
    for _ in range(200):
        env.step(0)
        assert np.all(np.hypot(*(env.sim.humans.position - env.sim.humans.goal).T) >= 0)
    assert not np.allclose(env.sim.humans.goal, first_goals)
    speed = np.hypot(*env.sim.humans.velocity.T)
    assert speed.max() > 0.5  # still walking


def test_new_orca_simulation_every_episode_no_stale_radii():
    env = CrowdNavEnv(randomize_attributes=True)
    env.reset(seed=0)
    sim1 = env.sim.human_policy._sim
    env.reset(seed=1)
    sim2 = env.sim.human_policy._sim
    assert sim1 is not sim2
    radii = [sim2.get_agent_radius(i) for i in range(5)]
    np.testing.assert_allclose(radii, env.sim.humans.radius + 0.01, atol=1e-6)
    speeds = [sim2.get_agent_max_speed(i) for i in range(5)]
    np.testing.assert_allclose(speeds, env.sim.humans.v_pref, atol=1e-6)
