"""Shared fixtures: tiny hand-placed scenes for golden-value tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from crowdnav_env.gym_env import CrowdNavEnv

#: The repository's root and the tests' data folder (tests/ mirrors the packages, so files sit at
#: different depths).
REPO = Path(__file__).resolve().parents[1]
DATA = REPO / "tests" / "data"


@pytest.fixture(autouse=True, scope="session")
def _one_torch_thread():
    """Tests run with one torch thread: no oversubscription of the 2-core CI machine."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def place(env: CrowdNavEnv, robot_pos, robot_goal, humans=()):
    """Overwrite the episode after reset with a hand-built scene.

    humans: sequence of (position, goal) pairs; their count must equal the env's human_num.
    The ORCA simulation and the pymunk world are rebuilt so that nothing stale remains.
    """
    sim = env.sim
    sim.robots.position[0] = robot_pos
    sim.robots.goal[0] = robot_goal
    assert len(humans) == len(sim.humans)
    for j, (p, g) in enumerate(humans):
        sim.humans.position[j] = p
        sim.humans.goal[j] = g
        sim.humans.velocity[j] = 0.0
    sim.human_policy.reset(sim.humans, sim.robots, sim.robot_active)
    sim._build_world()
    return env


@pytest.fixture
def make_env():
    """Factory for raw (unwrapped) envs, reset with seed 0."""

    def factory(**kwargs) -> CrowdNavEnv:
        env = CrowdNavEnv(**kwargs)
        env.reset(seed=0)
        return env

    return factory


def straight_to_goal_action(env: CrowdNavEnv) -> int:
    """Discrete index of full speed along +y (heading 90 deg = heading number 4)."""
    index = 1 + 4 * 5 + 4
    assert np.allclose(env.action_table[index], [0.0, env.config.robot_v_pref], atol=1e-12)
    return index
