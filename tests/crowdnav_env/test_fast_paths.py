"""The scalar fast paths of the step and reset give exactly the numbers of the array code they replace."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from gymnasium import spaces

import crowdnav_env.placement as placement
import crowdnav_env.scenarios as scenarios
from crowdnav_env import CrowdNavConfig
from crowdnav_env.actions import ActionCheck, validate_action
from crowdnav_env.geometry import min_boundary_distance, smallest_gap
from crowdnav_env.gym_env import CrowdNavEnv
from crowdnav_env.humans import cap_speed, cap_speed_rows, preferred_velocity, preferred_velocity_rows
from crowdnav_env.kinematics import action_table, action_to_velocity, action_to_velocity_rows
from crowdnav_env.observation import observe
from crowdnav_env.parallel_env import CrowdNavParallelEnv


def _bits(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float64).view(np.uint64)


def test_smallest_gap_equals_the_minimum_of_min_boundary_distance_bit_for_bit():
    rng = np.random.default_rng(0)
    for _ in range(300):
        n = int(rng.integers(1, 8))
        a_pos, a_vel, a_r = rng.normal(size=2) * 3, rng.normal(size=2), float(rng.uniform(0.1, 0.5))
        pos, vel, rad = rng.normal(size=(n, 2)) * 3, rng.normal(size=(n, 2)), rng.uniform(0.1, 0.5, n)
        vel[rng.random(n) < 0.2] = a_vel  # zero relative velocity
        expected = min_boundary_distance(a_pos, a_vel, a_r, pos, vel, rad, 0.25).min()
        got = smallest_gap(*a_pos.tolist(), *a_vel.tolist(), a_r, pos.tolist(), vel.tolist(), rad.tolist(), 0.25)
        assert _bits(got) == _bits(expected)
    assert smallest_gap(0.0, 0.0, 0.0, 0.0, 0.3, [], [], [], 0.25) == math.inf


def test_speed_cap_and_preferred_velocity_rows_equal_the_array_versions_bit_for_bit():
    rng = np.random.default_rng(1)
    v_pref = rng.uniform(0.5, 1.5, 2000)
    # speeds around the cap (float32 rounding above it, well above it, below it, exactly at it)
    speed = v_pref * rng.choice([1.0, 1.0 + 1e-7, 1.0 + 2e-6, 1.1, 0.9, 1.0 + 1e-6], 2000)
    angle = rng.uniform(0, 2 * np.pi, 2000)
    vel = np.stack([speed * np.cos(angle), speed * np.sin(angle)], axis=1)
    expected = cap_speed(vel.copy(), v_pref)
    got = cap_speed_rows([tuple(v) for v in vel.tolist()], v_pref.tolist())
    assert (_bits(got) == _bits(expected)).all()
    pos, goal = rng.normal(size=(2000, 2)) * 2, rng.normal(size=(2000, 2)) * 2
    goal[:300] = pos[:300] + rng.normal(size=(300, 2)) * 0.3  # within 1 m of the goal
    expected = preferred_velocity(pos, goal, v_pref)
    got = preferred_velocity_rows(pos.tolist(), goal.tolist(), v_pref.tolist())
    assert (_bits(got) == _bits(expected)).all()


@pytest.mark.parametrize("kinematics", ["holonomic", "unicycle"])
def test_action_to_velocity_rows_equal_the_array_version_bit_for_bit(kinematics):
    rng = np.random.default_rng(2)
    actions = np.concatenate([rng.uniform(-1.5, 1.5, (500, 2)), action_table(kinematics, 1.0)])
    theta = rng.uniform(-np.pi, np.pi, len(actions))
    v_pref = np.full(len(actions), 1.0)
    vel, new_theta = action_to_velocity(kinematics, actions, theta, v_pref)
    got_vel, got_theta = action_to_velocity_rows(kinematics, actions.tolist(), theta.tolist(), v_pref.tolist())
    assert (_bits(got_vel) == _bits(vel)).all()
    assert (_bits(got_theta) == _bits(new_theta)).all()


@pytest.mark.parametrize("kinematics", ["holonomic", "unicycle"])
def test_action_check_maps_like_validate_action_and_rejects_what_it_rejects(kinematics):
    box = spaces.Box(-1.0, 1.0, (2,), np.float32)
    table = action_table(kinematics, 1.0)
    check = ActionCheck(box, table, kinematics, 1.0)
    rng = np.random.default_rng(3)
    edge = np.float32(1.0 + 5e-7)  # outside the box, inside the tolerance
    candidates = [rng.uniform(-1, 1, 2).astype(dt) for dt in (np.float32, np.float64) for _ in range(200)]
    candidates += [np.array([edge, -edge], np.float32), np.array([1.0 + 2e-6, 0.0]),
                   np.array([np.nan, 0.0], np.float32), np.array([np.inf, 0.0]), np.zeros(3, np.float32), [0.5, 0.5],
                   np.array([1, 0])]
    for a in candidates:
        try:
            expected = validate_action(a, box, table, kinematics, 1.0)
        except ValueError as error:
            with pytest.raises(ValueError) as raised:
                check(a)
            assert str(raised.value) == str(error)
            continue
        assert _bits(check(a)).tolist() == _bits(expected).tolist()
    discrete = ActionCheck(spaces.Discrete(81), table, kinematics, 1.0)
    for a in [0, 80, np.int64(7), np.int32(12), np.uint8(3), np.array(5), np.array([6])]:
        assert discrete(a) == tuple(validate_action(a, spaces.Discrete(81), table, kinematics, 1.0).tolist())
    for bad in [81, -1, np.int64(81), True, 1.5, "3"]:
        with pytest.raises(ValueError, match="action"):
            discrete(bad)


def test_observations_kept_across_steps_never_change():
    env = CrowdNavEnv(human_num=5, action_type="continuous")
    obs, _ = env.reset(seed=4)
    kept = [obs]
    copies = [{k: v.copy() for k, v in obs.items()}]
    for _ in range(40):
        obs, _, term, trunc, _ = env.step(np.array([0.1, 0.9], np.float32))
        kept.append(obs)
        copies.append({k: v.copy() for k, v in obs.items()})
        if term or trunc:
            break
    for o, c in zip(kept, copies):
        for key in c:
            np.testing.assert_array_equal(o[key], c[key])


def test_the_block_observation_equals_observe_and_follows_in_place_edits():
    env = CrowdNavEnv(human_num=4)
    env.reset(seed=5)
    env.step(3)
    sim = env.sim

    def generic():
        return observe(sim.robots, sim.humans, sim.robot_active, 0, env._slots, env._dtype)

    for key, value in generic().items():
        assert value.dtype == np.float32
        np.testing.assert_array_equal(env._obs()[key], value)
    sim.humans.position[1] = (1.5, -2.5)  # an in-place edit writes through to the block
    sim.robots.goal[0] = (3.0, 3.0)
    assert env._obs()["humans"][1, :2].tolist() == [1.5, -2.5]
    assert env._obs()["robot"][5:7].tolist() == [3.0, 3.0]
    sim.humans.velocity = np.ones((4, 2))  # a replaced array: the generic path
    np.testing.assert_array_equal(env._obs()["humans"], generic()["humans"])


def _scenes(config: CrowdNavConfig, seeds) -> list[np.ndarray]:
    out = []
    for s in seeds:
        robots, humans = scenarios.spawn(config, np.random.default_rng(s))
        out.append(np.concatenate([robots.full_state(), humans.full_state()]))
    return out


@pytest.mark.parametrize(
    ("scenario", "human_num"), [("circle_crossing", 20), ("square_crossing", 15), ("circle_crossing", 6)]
)
def test_placement_draws_the_same_scenes_with_python_head_checks_array_checks_and_no_mirror_shortcut(
    monkeypatch, scenario, human_num
):
    config = CrowdNavConfig(human_num=human_num, scenario=scenario)
    seeds = range(12)
    default = _scenes(config, seeds)
    monkeypatch.setattr(placement, "SCALAR_TESTS", 0)  # every candidate checked as arrays
    arrays_only = _scenes(config, seeds)
    monkeypatch.setattr(placement, "SCALAR_TESTS", 10**9)  # each first round checked in Python
    python_only = _scenes(config, seeds)
    monkeypatch.setattr(scenarios, "crossing_rules", _unmirrored(scenarios.crossing_rules))  # goals tested too
    unmirrored = _scenes(config, seeds)
    for a, b, c, d in zip(default, arrays_only, python_only, unmirrored):
        assert (_bits(a) == _bits(b)).all() and (_bits(a) == _bits(c)).all() and (_bits(a) == _bits(d)).all()


def _unmirrored(make):
    return lambda config: dataclasses.replace(make(config), mirrored=False)


def test_sim_step_rejects_actions_of_the_wrong_shape():
    env = CrowdNavParallelEnv(robot_num=2, human_num=2)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(2, 2\)"):
        env.sim.step(np.zeros((3, 2)))
    assert env.sim.step_count == 0


def test_preferred_velocity_rows_with_every_goal_within_one_metre_equal_the_array_version_bit_for_bit():
    rng = np.random.default_rng(2)
    v_pref = rng.uniform(0.5, 1.5, 5)
    for scale in (0.3, 0.7071, 0.99999999, 1.0 - 2e-9):  # the last two: squared distances just under 1
        for _ in range(200):
            pos = rng.normal(size=(5, 2)) * 3
            direction = rng.normal(size=(5, 2))
            goal = pos + direction / np.hypot(direction[:, 0], direction[:, 1])[:, None] * scale
            expected = preferred_velocity(pos, goal, v_pref)
            got = preferred_velocity_rows(pos.tolist(), goal.tolist(), v_pref.tolist())
            assert (_bits(got) == _bits(expected)).all(), scale


def _episode_record(env: CrowdNavEnv, seed: int, write_every_velocity: bool) -> list[np.ndarray]:
    """Observations and rewards of one seeded episode with hand edits of the humans' velocities
    (in place: to another value, and a zero to -0.0) on steps 10 and 20."""
    obs, _ = env.reset(seed=seed)
    out = [v for v in obs.values()]
    actions = np.random.default_rng(seed).uniform(-1, 1, (env.config.max_steps, 2)).astype(np.float32)
    for t, a in enumerate(actions):
        if t == 10:
            env.sim.humans.velocity[0] = (0.25, -0.5)
        if t == 20:
            env.sim.humans.velocity[1] = (-0.0, env.sim.humans.velocity[1, 1])
        if write_every_velocity:
            env.sim.human_policy._held = None
        obs, r, term, trunc, info = env.step(a)
        out += [*obs.values(), np.array([r, info["min_dist"]])]
        if term or trunc:
            break
    return out


@pytest.mark.parametrize("kwargs", [{}, {"nonstop_human": True, "robot_visible": True}, {"human_num": 12}])
def test_writing_only_the_velocities_rvo2_does_not_hold_gives_the_episodes_of_writing_every_one(kwargs):
    fast = CrowdNavEnv(action_type="continuous", **kwargs)
    every = CrowdNavEnv(action_type="continuous", **kwargs)
    for seed in range(4):
        a, b = _episode_record(fast, seed, False), _episode_record(every, seed, True)
        assert len(a) == len(b)
        for x, y in zip(a, b):
            assert x.dtype == y.dtype and (x.view(np.uint8) == y.view(np.uint8)).all()


def test_without_the_speed_cap_the_state_velocities_are_those_rvo2_holds_so_none_is_written_again():
    env = CrowdNavEnv(human_num=6, legacy={"uncapped_human_speed": True})
    env.reset(seed=3)
    policy = env.sim.human_policy
    written = []
    for _ in range(30):
        env.step(0)
        rvo = policy._sim
        held = [rvo.get_agent_velocity(i).to_tuple() for i in range(6)]
        assert [tuple(v) for v in env.sim.humans.velocity.tolist()] == held
        written.append(sum(h != tuple(v) for h, v in zip(policy._held, env.sim.humans.velocity.tolist())))
    assert written == [0] * 30
