"""Scenario: validation, JSON round trip, and reset(options={"scenario": s}) replaying an episode."""

from __future__ import annotations

import numpy as np
import pytest

import crowdnav_env
from crowdnav_env import HumanSpec, RobotSpec, Scenario, ScenarioError
from crowdnav_env.gym_env import CrowdNavEnv


def rollout(env, reset_kwargs, steps=40):
    obs, _ = env.reset(**reset_kwargs)
    out = [np.concatenate([np.ravel(v) for v in obs.values()])]
    rewards = []
    for t in range(steps):
        obs, r, term, trunc, info = env.step((7 * t + 3) % 81)
        out.append(np.concatenate([np.ravel(v) for v in obs.values()]))
        rewards.append((r, info["event"], info["min_dist"]))
        if term or trunc:
            break
    return np.stack(out), rewards


@pytest.mark.parametrize("scenario", ["circle_crossing", "square_crossing", "corridor", "doorway", "obstacle_field"])
def test_generated_scenario_round_trips_through_json_and_replays_the_seeded_episode(scenario):
    env = CrowdNavEnv(scenario=scenario, circle_radius=5.0 if scenario == "corridor" else 4.0)
    env.reset(seed=11)
    drawn = env.sim.scenario
    again = Scenario.from_json(drawn.to_json())
    assert again == drawn
    seeded = rollout(env, {"seed": 11})
    replayed = rollout(env, {"seed": 11, "options": {"scenario": again}})
    np.testing.assert_array_equal(seeded[0], replayed[0])
    assert seeded[1] == replayed[1]


def test_hand_built_scenario_sets_exactly_the_given_state():
    s = Scenario(
        robots=(RobotSpec((0.5, -3.0), (0.5, 3.0), 1.0),),
        humans=tuple(HumanSpec((float(i), 2.0), (float(i), -2.0), 0.35, 0.8) for i in range(5)),
    )
    env = CrowdNavEnv(randomize_attributes=True)
    obs, _ = env.reset(seed=0, options={"scenario": s})
    np.testing.assert_allclose(obs["robot"], [0.5, -3.0, 0, 0, 0.3, 0.5, 3.0, 1.0, 1.0], atol=1e-7)
    np.testing.assert_allclose(obs["humans"][:, 0], np.arange(5.0))
    np.testing.assert_allclose(obs["humans"][:, 4], 0.35, atol=1e-7)
    np.testing.assert_array_equal(env.sim.humans.v_pref, 0.8)


def test_clockwise_polygon_is_stored_counter_clockwise_and_non_convex_raises():
    s = Scenario(robots=(RobotSpec((0, -4), (0, 4), 0.0),), polygons=(((0, 0), (0, 1), (1, 1), (1, 0)),))
    assert s.polygons[0] == ((1.0, 0.0), (1.0, 1.0), (0.0, 1.0), (0.0, 0.0))
    with pytest.raises(ScenarioError, match="polygon 0 must be convex"):
        Scenario(robots=s.robots, polygons=(((0, 0), (2, 0), (1, 0.2), (1, 2)),))
    with pytest.raises(ScenarioError, match="segment 0 must have non-zero length"):
        Scenario(robots=s.robots, segments=(((1, 1), (1, 1)),))
    with pytest.raises(ScenarioError, match="human radius must be a finite number > 0"):
        HumanSpec((0, 0), (1, 1), -0.3, 1.0)
    with pytest.raises(ScenarioError, match=r"unknown scenario key\(s\) \['walls'\]"):
        Scenario.from_dict({"robots": [], "walls": []})


def test_scenario_that_does_not_fit_the_env_raises():
    env = CrowdNavEnv()
    robot = (RobotSpec((0, -4), (0, 4), 0.0),)
    with pytest.raises(ValueError, match="needs robot_num=1 and human_num=5"):
        env.reset(options={"scenario": Scenario(robots=robot)})
    humans = tuple(HumanSpec((i, 0), (i, 1), 0.3, 1.0) for i in range(5))
    with pytest.raises(ValueError, match="observation holds 0"):
        env.reset(options={"scenario": Scenario(robots=robot, humans=humans, segments=(((-1, 1), (1, 1)),))})
    far = tuple(HumanSpec((i, 900), (i, 1), 0.3, 1.0) for i in range(5))
    with pytest.raises(ValueError, match="coordinates must lie within"):
        env.reset(options={"scenario": Scenario(robots=robot, humans=far)})


def test_generators_are_chosen_by_name_or_passed_as_objects():
    by_name = CrowdNavEnv(scenario="doorway")
    by_object = CrowdNavEnv(scenario=crowdnav_env.Doorway())
    a, _ = by_name.reset(seed=5)
    b, _ = by_object.reset(seed=5)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    wide = CrowdNavEnv(scenario=crowdnav_env.Doorway(gap=2.0))
    o, _ = wide.reset(seed=5)
    assert o["obstacles"][0, 2] == pytest.approx(-1.0) and o["obstacles"][1, 0] == pytest.approx(1.0)
