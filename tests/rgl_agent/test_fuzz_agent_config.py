"""Fuzzing of the agents' settings: ``rgl_agent.make_policy(name, obs_space, act_space, ...)``.

Contract: every draw of (policy name, spaces of an env of any crowd size and action kind, config,
seed, depth, width, mask_terminal, safety_margin, unknown keywords) either raises ``ValueError`` /
``TypeError`` naming the bad argument, or builds a policy whose ``predict`` on real env
observations returns an action inside the action space, within a bounded CPU and wall time.

The planner's tree grows as width ** (depth - 1) * 81 successor states per decision: settings
whose tree is too large to search are refused, as is a ``mask_terminal`` that is not a bool.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from fuzz_support import FUZZ, Budget
from hypothesis import event, given
from hypothesis import strategies as st

import rgl_agent
from crowdnav_env.gym_env import CrowdNavEnv

PLANNING = ("lm-sarl-linear", "rgl-linear", "mp-rgl-onestep", "mp-rgl-multistep")
BAD_DEPTH = st.sampled_from([0, -1, 1.5, 2.0, "2", True, float("nan"), np.int64(2), [2]])
BAD_WIDTH = st.sampled_from([0, -2, 2.5, "all", False, float("inf"), [1]])
BAD_MARGIN = st.sampled_from([-0.1, float("nan"), float("-inf"), "0.2", None, True, [0.1]])


@st.composite
def agent_setup(draw) -> tuple[str, dict, dict]:
    """(policy name, env kwargs, make_policy kwargs)."""
    name = draw(st.sampled_from(rgl_agent.POLICY_NAMES + ("mp-rgl", "bogus")) if draw(st.integers(0, 15)) == 0
                else st.sampled_from(rgl_agent.POLICY_NAMES))
    env_kwargs = {
        "human_num": draw(st.integers(0, 12)),
        "action_type": draw(st.sampled_from(["discrete", "continuous"])),
        "kinematics": draw(st.sampled_from(["holonomic", "unicycle"])),
        "time_step": draw(st.sampled_from([0.1, 0.25, 0.5])),
        "robot_v_pref": draw(st.floats(0.3, 2.0)),
        "randomize_attributes": draw(st.booleans()),
    }
    kwargs: dict = {}
    if draw(st.booleans()):
        kwargs["seed"] = draw(st.integers(0, 2**63 - 1) | st.none())
    if draw(st.booleans()):
        kwargs["config"] = "env"  # replaced by the env's config
    if name in PLANNING or name not in rgl_agent.POLICY_NAMES:
        if draw(st.booleans()):
            depth = draw(st.integers(1, 3))
            kwargs["depth"] = depth
            # keep the tree small enough for the wall budget on a loaded CPU: width ** (depth - 1) <= 9
            # (LM-SARL at depth 2 with all 81 actions takes ~2 s per decision)
            # (a depth > 1 without a width keeps the class default, all 81 actions for the linear
            # methods: see test_a_planning_tree_too_large_to_search_is_refused_naming_depth_and_width)
            if depth > 1 or draw(st.booleans()):
                kwargs["width"] = draw(st.integers(1, 9 if depth <= 2 else 3)
                                       | (st.none() if depth == 1 else st.just(2)))
        if draw(st.integers(0, 3)) == 0:
            kwargs["mask_terminal"] = draw(st.booleans())
    elif draw(st.booleans()):
        kwargs["safety_margin"] = draw(st.floats(0.0, 1.0))
    mode = draw(st.integers(0, 5))
    if mode == 0:  # one invalid value
        which = draw(st.sampled_from(["depth", "width", "safety_margin", "seed", "config", "unknown"]))
        kwargs[which] = draw(
            {
                "depth": BAD_DEPTH,
                "width": BAD_WIDTH,
                "safety_margin": BAD_MARGIN,
                "seed": st.sampled_from([-1, "0", 1.5]),
                "config": st.sampled_from([{}, "CrowdCircle-v0", 5]),
                "unknown": st.just(1),
            }[which]
        )
        if which == "unknown":
            kwargs[draw(st.sampled_from(["hidden", "lr", "gamma", "device"]))] = kwargs.pop("unknown")
    return name, env_kwargs, kwargs


def run_agent(name: str, env_kwargs: dict, kwargs: dict, seed: int) -> str:
    env = CrowdNavEnv(**env_kwargs)
    if kwargs.get("config") == "env":
        kwargs = {**kwargs, "config": env.config}
    budget = Budget()
    try:
        policy = rgl_agent.make_policy(name, env.observation_space, env.action_space, **kwargs)
    except (ValueError, TypeError) as e:
        msg = str(e)
        assert msg, "error without a message"
        named = [k for k in list(kwargs) + ["policy", "config", "seed", "argument"] if k in msg]
        assert named, f"the error does not name the bad argument: {msg!r} (kwargs {kwargs})"
        return "rejected"
    obs, _ = env.reset(seed=seed)
    for step in range(2):
        action, state = policy.predict(obs, deterministic=True)
        assert state is None
        assert env.action_space.contains(np.asarray(action, dtype=env.action_space.dtype)), (
            f"{name}: action {action!r} outside {env.action_space}"
        )
        if env.action_space.shape == (2,):
            assert np.all(np.isfinite(action))
        obs, reward, terminated, truncated, _ = env.step(action)
        assert math.isfinite(reward)
        if terminated or truncated:
            obs, _ = env.reset(seed=seed + step + 1)
    budget.check(f"{name} {kwargs}: build + 2 decisions")
    return "ran"


@FUZZ
@given(setup=agent_setup(), seed=st.integers(0, 2**31 - 1))
def test_fuzz_agent_settings(setup, seed):
    name, env_kwargs, kwargs = setup
    event(run_agent(name, env_kwargs, kwargs, seed))


@pytest.mark.parametrize("name", rgl_agent.POLICY_NAMES)
def test_every_policy_on_an_empty_and_a_crowded_scene(name):
    for human_num in (0, 1, 20):
        assert run_agent(name, {"human_num": human_num, "circle_radius": 8.0}, {"seed": 0}, 0) == "ran"


def test_unknown_policy_name_lists_the_valid_ones():
    env = CrowdNavEnv()
    with pytest.raises(ValueError, match=r"unknown policy 'sarl'; valid names are \["):
        rgl_agent.make_policy("sarl", env.observation_space, env.action_space)


# ---------------------------------------------------------------------- planning budget and flags
@pytest.mark.parametrize("name, depth, width", [("mp-rgl-multistep", 5, None), ("mp-rgl-multistep", 4, 81),
                                                ("mp-rgl-multistep", 8, 10), ("lm-sarl-linear", 3, -1)])
def test_a_planning_tree_too_large_to_search_is_refused_naming_depth_and_width(name, depth, width):
    """One decision expands width ** (depth - 1) * 81 successor states (depth 5 with all actions:
    3.5e9 graph evaluations): make_policy refuses such settings before any planning."""
    env = CrowdNavEnv()
    policy = None
    with pytest.raises(ValueError, match="depth|width"):
        policy = rgl_agent.make_policy(name, env.observation_space, env.action_space, depth=depth, width=width)
    assert policy is None


@pytest.mark.parametrize("value", ["False", "no", 0.5, [0]])
def test_a_mask_terminal_that_is_not_a_bool_is_refused(value):
    env = CrowdNavEnv()
    with pytest.raises((ValueError, TypeError), match="mask_terminal"):
        rgl_agent.make_policy("mp-rgl-onestep", env.observation_space, env.action_space, mask_terminal=value)
