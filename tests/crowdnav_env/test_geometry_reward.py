"""The shared geometry and reward function: closed forms, a pymunk oracle, torch parity."""

from __future__ import annotations

import math

import numpy as np
import pymunk
import pytest
import torch

from crowdnav_env import CrowdNavConfig, RewardFunction
from crowdnav_env.geometry import min_boundary_distance, min_center_distance
from crowdnav_env.world import World


def test_closest_approach_by_hand():
    # B starts 2 m to the right of A and moves left at 1 m/s past A's position at y = 0.5:
    # minimum centre distance 0.5 m at t = 2 s.
    d = min_center_distance(np.array([2.0, 0.5]), np.array([-1.0, 0.0]), 3.0)
    assert d == pytest.approx(0.5)
    # The interval ends before the closest approach: distance at t = 1 is hypot(1, 0.5).
    assert min_center_distance(np.array([2.0, 0.5]), np.array([-1.0, 0.0]), 1.0) == pytest.approx(math.hypot(1, 0.5))
    # Moving apart: the start is closest.
    assert min_center_distance(np.array([2.0, 0.0]), np.array([1.0, 0.0]), 1.0) == pytest.approx(2.0)
    # No relative motion.
    assert min_center_distance(np.array([0.3, 0.4]), np.zeros(2), 1.0) == pytest.approx(0.5)


def test_closest_approach_agrees_with_pymunk_swept_circle():
    # In A's frame, B sweeps a segment; pymunk's swept-circle query against a circle of radius
    # r_a at the origin hits exactly when the boundary gap goes negative.
    rng = np.random.default_rng(0)
    space = pymunk.Space()
    body = pymunk.Body(body_type=pymunk.Body.STATIC)
    disc = pymunk.Circle(body, 0.3)
    space.add(body, disc)
    agree = 0
    for _ in range(2000):
        p = rng.uniform(-2, 2, 2)
        v = rng.uniform(-3, 3, 2)
        gap = float(min_boundary_distance(np.zeros(2), np.zeros(2), 0.3, p, v, 0.3, 0.25))
        if abs(gap) < 1e-6:
            continue
        hit = disc.segment_query(tuple(p), tuple(p + v * 0.25), 0.3) is not None
        assert hit == (gap < 0), (p, v, gap)
        agree += 1
    assert agree > 1900


def test_geometry_numpy_and_torch_agree():
    rng = np.random.default_rng(1)
    p, v = rng.normal(size=(64, 2)), rng.normal(size=(64, 2))
    a = min_center_distance(p, v, 0.25)
    b = min_center_distance(torch.from_numpy(p), torch.from_numpy(v), 0.25)
    assert isinstance(b, torch.Tensor)
    np.testing.assert_allclose(a, b.numpy(), rtol=1e-12)


def test_reward_terms_and_precedence():
    f = RewardFunction.from_config(CrowdNavConfig())
    d = np.array([-0.1, -0.1, 0.1, 0.1, 0.3, np.inf, 0.0])
    reached = np.array([False, True, False, True, False, False, False])
    r = f(d, reached)
    np.testing.assert_allclose(r, [-0.25, -0.25, -0.0125, 1.0, 0.0, 0.0, -0.025])
    for i in range(len(d)):  # Python scalars, as the env's step passes them
        terms = f.terms(float(d[i]), bool(reached[i]))
        assert all(type(v) is float for v in terms.values())
        assert f(float(d[i]), bool(reached[i])) == pytest.approx(r[i]) == sum(terms.values())
    assert f.terms(0.5, False) == {"success": 0.0, "collision": 0.0, "discomfort": 0.0}
    assert str(f.terms(-0.1, False)["discomfort"]) == "0.0"  # no negative zeros
    t = f(torch.tensor(d), torch.tensor(reached))
    np.testing.assert_allclose(t.numpy(), r)


def test_reward_reads_its_configuration():
    cfg = CrowdNavConfig(
        success_reward=2.0, collision_penalty=-1.0, discomfort_dist=0.5, discomfort_penalty_factor=1.0, time_step=0.5
    )
    f = RewardFunction.from_config(cfg)
    assert f(-0.01, True) == -1.0
    assert f(1.0, True) == 2.0
    assert f(0.25, False) == pytest.approx((0.25 - 0.5) * 1.0 * 0.5)


def test_world_static_geometry_swept_disc():
    world = World(np.array([0.3]))
    world.add_segment((-5.0, 1.0), (5.0, 1.0))
    # Crossing the wall inside the step is a contact even though both end points clear it.
    assert world.static_clearance(np.array([0.0, 0.0]), np.array([0.0, 8.0]), 0.3, 0.25) < 0
    # Parallel to the wall, 1 m away: gap 1 - 0.3.
    assert world.static_clearance(np.array([0.0, 0.0]), np.array([1.0, 0.0]), 0.3, 0.25) == pytest.approx(0.7)
    assert World(np.array([0.3])).static_clearance(np.zeros(2), np.zeros(2), 0.3, 0.25) == math.inf
