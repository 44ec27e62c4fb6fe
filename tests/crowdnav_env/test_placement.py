"""Crowd placement equals the one-candidate-at-a-time rejection sampling it implements: the same
accepted starts and goals, the same restarts, and the Generator left in the same state, for every
world that places humans, crowded ones near the refusal limit included."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import crowdnav_env.placement as placement
import crowdnav_env.scenarios as scenarios
from crowdnav_env import CrowdNavConfig
from crowdnav_env.generators import GENERATORS
from crowdnav_env.obstacle_geometry import points_clearance


def _same_state(a, b) -> bool:
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same_state(a[k], b[k]) for k in a)
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and np.array_equal(a, b)
    return a == b


def _reference_fit(config, rng, rules, radius, v_pref, agents):
    """The first candidate, in drawing order, clear of the placed agents and the obstacles; every
    round drawn from ``rng`` by ``rules.draw`` (16, 32, ... up to the cap) and drawn whole."""
    sep = config.human_separation
    tried, batch = 0, 16
    max_batch = max(16, min(4096, 1_000_000 // max(1, 2 * len(agents))))
    fit = None
    while tried < config.spawn_max_attempts and fit is None:
        n = min(batch, config.spawn_max_attempts - tried)
        tried += n
        batch = min(2 * batch, max_batch)
        start, goal = rules.draw(config, rng, v_pref, n)
        clear = np.ones(n, dtype=bool)
        if rules.edges.shape[0]:
            clear = (points_clearance(start, rules.edges, list(rules.polygons)) >= radius + sep) & (
                points_clearance(goal, rules.edges, list(rules.polygons)) >= radius + sep)
        for (sx, sy), (gx, gy), free in zip(start.tolist(), goal.tolist(), clear.tolist()):
            if free and all(_keeps_clear((sx, sy), (gx, gy), a, radius, sep, rules.pairwise_all) for a in agents):
                fit = ((sx, sy), (gx, gy))
                break
    return fit


def _keeps_clear(start, goal, agent, radius, sep, pairwise_all) -> bool:
    (a_start, a_goal, r) = agent[:3]
    c = radius + r + sep
    pairs = [(p, q) for p in (start, goal) for q in (a_start, a_goal)] if pairwise_all else [
        (start, a_start), (goal, a_goal)]
    return all((p[0] - q[0]) * (p[0] - q[0]) + (p[1] - q[1]) * (p[1] - q[1]) >= c * c for p, q in pairs)


def _reference_spawn(config, rng, rules):
    """(agents as (start, goal, radius, v_pref), restarts), or (None, tries) when every try fails."""
    k, total = config.robot_num, config.robot_num + config.human_num
    tries = max(1, min(200, 20_000 // max(total, 1)))
    for restart in range(tries):
        agents = [(rules.robot_start, rules.robot_goal, config.robot_radius, config.robot_v_pref)]
        for i in range(1, total):
            if i < k:
                radius, v_pref = config.robot_radius, config.robot_v_pref
            elif config.randomize_attributes:
                v_pref, radius = float(rng.uniform(0.5, 1.5)), float(rng.uniform(0.3, 0.5))
            else:
                radius, v_pref = config.human_radius, config.human_v_pref
            fit = _reference_fit(config, rng, rules, radius, v_pref, agents)
            if fit is None:
                break
            agents.append((*fit, radius, v_pref))
        else:
            return agents, restart
    return None, tries


def _rows(agents) -> np.ndarray:
    return np.array([[*s, *g, r, v] for s, g, r, v in agents], dtype=np.float64)


def _placed_rows(robots, humans) -> np.ndarray:
    return np.concatenate([np.concatenate([a.position, a.goal, a.radius[:, None], a.v_pref[:, None]], axis=1)
                           for a in (robots, humans)])


def _generator(kind: str, seed: int) -> np.random.Generator:
    return {"pcg64": np.random.default_rng, "mt19937": lambda s: np.random.Generator(np.random.MT19937(s)),
            "philox": lambda s: np.random.Generator(np.random.Philox(s))}[kind](seed)


def _check_seeds(config: CrowdNavConfig, seeds, kind: str = "pcg64") -> None:
    generator = GENERATORS[config.scenario]
    for seed in seeds:
        placed_rng, reference_rng = _generator(kind, seed), _generator(kind, seed)
        obstacles = generator.obstacles(placed_rng, config)
        assert generator.obstacles(reference_rng, config) == obstacles
        rules = generator.spawn_rules(config, *obstacles)
        expected, restarts = _reference_spawn(config, reference_rng, rules)
        if expected is None:
            with pytest.raises(scenarios.ConfigError, match="too dense to place"):
                scenarios.spawn_counted(config, placed_rng, rules)
        else:
            robots, humans, got_restarts = scenarios.spawn_counted(config, placed_rng, rules)
            got = _placed_rows(robots, humans)
            assert (got.view(np.uint64) == _rows(expected).view(np.uint64)).all(), (config.scenario, seed)
            assert got_restarts == restarts, (config.scenario, seed)
        assert _same_state(placed_rng.bit_generator.state, reference_rng.bit_generator.state), (config.scenario, seed)


CASES = [  # (settings, seeds): every world that places humans, sparse to crowded
    ({"scenario": "circle_crossing", "human_num": 5}, 40),
    ({"scenario": "circle_crossing", "human_num": 10}, 40),
    ({"scenario": "circle_crossing", "human_num": 20}, 40),
    ({"scenario": "circle_crossing", "human_num": 21}, 25),  # the densest accepted at radius 4 m
    ({"scenario": "circle_crossing", "human_num": 8, "robot_num": 3, "robot_v_pref": 0.8}, 30),  # robots first
    ({"scenario": "square_crossing", "human_num": 10}, 40),
    ({"scenario": "square_crossing", "human_num": 30}, 25),
    ({"scenario": "corridor", "human_num": 8, "circle_radius": 5.0}, 30),
    ({"scenario": "corridor", "human_num": 14, "circle_radius": 5.0}, 20),
    ({"scenario": "doorway", "human_num": 6}, 30),
    ({"scenario": "doorway", "human_num": 12}, 20),
    ({"scenario": "obstacle_field", "human_num": 5}, 30),  # obstacles drawn first: rng.integers buffers 32 bits
    ({"scenario": "obstacle_field", "human_num": 12}, 20),
    ({"scenario": "circle_crossing", "human_num": 12, "randomize_attributes": True}, 20),  # rounds one at a time
    ({"scenario": "circle_crossing", "human_num": 6, "spawn_max_attempts": 37}, 30),  # partial last rounds
]


@pytest.mark.parametrize(("settings", "seeds"), CASES, ids=lambda c: "-".join(f"{v}" for v in c.values())
                         if isinstance(c, dict) else str(c))
def test_placement_gives_the_reference_scenes_restarts_and_generator_state(settings, seeds):
    _check_seeds(CrowdNavConfig.from_kwargs(**settings), range(seeds))


def test_placement_refusing_a_crowd_leaves_the_generator_where_the_reference_does():
    config = CrowdNavConfig(human_num=12, spawn_max_attempts=3)  # few candidates: every try fails
    _check_seeds(config, range(3))


@pytest.mark.parametrize("kind", ["mt19937", "philox"])
def test_placement_with_bit_generators_that_cannot_rewind_by_advance_equals_the_reference(kind):
    _check_seeds(CrowdNavConfig(human_num=20), range(10), kind)


@pytest.mark.parametrize(("knob", "value"), [("SCALAR_TESTS", 0), ("SCALAR_TESTS", 10**9), ("ARRAY_CHUNK", 1),
                                             ("ARRAY_CHUNK", 10**9), ("MAX_AHEAD", 16)])
def test_placement_equals_the_reference_whatever_python_head_array_chunk_and_block_sizes(monkeypatch, knob, value):
    monkeypatch.setattr(placement, knob, value)
    _check_seeds(CrowdNavConfig(human_num=20), range(12))
    _check_seeds(CrowdNavConfig(human_num=15, scenario="square_crossing"), range(8))


def test_nonstop_respawn_equals_the_reference_fit_against_the_current_agents():
    config = CrowdNavConfig(human_num=10, nonstop_human=True)
    rules = scenarios.crossing_rules(config)
    for seed in range(30):
        robots, humans = scenarios.spawn(config, np.random.default_rng(seed))
        humans.position[:] += np.random.default_rng(seed + 100).normal(0.0, 0.5, humans.position.shape)
        rng, reference_rng = np.random.default_rng(seed + 1), np.random.default_rng(seed + 1)
        index = seed % config.human_num
        others = [(tuple(p), tuple(g), r) for j, (p, g, r) in enumerate(zip(
            np.concatenate([robots.position, humans.position]).tolist(),
            np.concatenate([robots.goal, humans.goal]).tolist(),
            np.concatenate([robots.radius, humans.radius]).tolist())) if j != config.robot_num + index]
        unmirrored = dataclasses.replace(rules, mirrored=False)
        expected = _reference_fit(config, reference_rng, unmirrored, float(humans.radius[index]),
                                  float(humans.v_pref[index]), others)
        moved = scenarios.respawn_human(config, rng, index, humans, robots, rules)
        assert moved == (expected is not None)
        if moved:
            assert humans.position[index].tolist() == list(expected[0])
            assert humans.goal[index].tolist() == list(expected[1])
            (sx, sy), (gx, gy) = expected
            assert humans.theta[index] == math.atan2(gy - sy, gx - sx)
            assert humans.velocity[index].tolist() == [0.0, 0.0]
        assert _same_state(rng.bit_generator.state, reference_rng.bit_generator.state)
