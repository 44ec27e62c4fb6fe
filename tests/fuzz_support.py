"""What the fuzz tests share: the settings strategies, the per-example budget, the episode runner
and its contract checks (see tests/crowdnav_env/test_fuzz_env_config.py for the contract)."""

from __future__ import annotations

import math
import os
import time

import numpy as np
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

import crowdnav_env
from crowdnav_env import ConfigError
from crowdnav_env.gym_env import CrowdNavEnv
from crowdnav_env.reward import EVENTS

EXAMPLES = int(os.environ.get("FUZZ_EXAMPLES", "40"))
# Per example (construction + reset + one full episode): at most CPU_LIMIT_S of this process's
# CPU time (the work itself, robust to the shared machine's load) and WALL_CAP_S of wall time (a
# blocking hang burns no CPU).
CPU_LIMIT_S = 5.0
WALL_CAP_S = 30.0


class Budget:
    """Wall and CPU time since construction, checked against the per-example limits."""

    def __init__(self) -> None:
        self.wall0, self.cpu0 = time.perf_counter(), time.process_time()

    def check(self, what: str) -> None:
        wall, cpu = time.perf_counter() - self.wall0, time.process_time() - self.cpu0
        assert cpu < CPU_LIMIT_S and wall < WALL_CAP_S, (
            f"{what} took {cpu:.1f} s CPU / {wall:.1f} s wall (limits {CPU_LIMIT_S} s CPU, {WALL_CAP_S} s wall)"
        )

FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,  # the wall time is asserted inside the test (hypothesis' deadline re-runs flakily on a shared CPU)
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    print_blob=True,
)

# ---------------------------------------------------------------------- strategies
BAD_NUMBERS = st.sampled_from(
    [0, 0.0, -1, -0.25, -1e-9, float("nan"), float("inf"), -float("inf"), True, False, "1", None, [1.0],
     np.float32(0.3), complex(1, 0)]
)
BAD_INTS = st.sampled_from([-1, -100, 2.5, 3.0, float("nan"), True, "5", None, np.int64(3)])
BAD_CHOICES = st.sampled_from(["", "bogus", None, 1, "Circle_Crossing", ("holonomic",)])
BAD_BOOLS = st.sampled_from([0, 1, "yes", "False", None, np.bool_(True), 1.0])


BAD_NONNEG = st.sampled_from([-1e-9, -0.2, float("nan"), float("inf"), True, "0.2", None])
BAD_REWARD = st.sampled_from([float("nan"), float("inf"), -float("inf"), "1", None, True])


def floats(lo: float, hi: float) -> st.SearchStrategy:
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


def orca_settings() -> st.SearchStrategy:
    return st.fixed_dictionaries(
        {},
        optional={
            "neighbor_dist": floats(0.1, 30.0),
            "max_neighbors": st.integers(1, 20),
            "time_horizon": floats(0.05, 10.0),
            "time_horizon_obst": floats(0.05, 10.0),
            # above ~0.5 m the inflated ORCA discs overlap at spawn: see test_known_orca_margin_*
            "radius_margin": floats(0.0, 0.3),
        },
    )


BAD_ORCA = st.one_of(
    st.sampled_from([{"horizon": 5.0}, "orca", 5, None, {"max_neighbors": 0}, {"max_neighbors": 2.0}]),
    st.builds(lambda k, v: {k: v}, st.sampled_from(["neighbor_dist", "time_horizon", "time_horizon_obst"]),
              BAD_NUMBERS),
    st.builds(lambda v: {"radius_margin": v}, BAD_NONNEG),
)

#: setting -> (strategy of valid values, strategy of invalid values)
SETTINGS = {
    "scenario": (st.sampled_from(crowdnav_env.config.SCENARIOS), BAD_CHOICES),
    "human_num": (st.integers(0, 12) | st.integers(13, 60), BAD_INTS),
    "circle_radius": (floats(0.3, 15.0), BAD_NUMBERS),
    "square_width": (floats(0.5, 40.0), BAD_NUMBERS),
    "randomize_attributes": (st.booleans(), BAD_BOOLS),
    "nonstop_human": (st.booleans(), BAD_BOOLS),
    "robot_visible": (st.booleans(), BAD_BOOLS),
    "kinematics": (st.sampled_from(crowdnav_env.config.KINEMATICS), BAD_CHOICES),
    "human_policy": (st.sampled_from(crowdnav_env.config.HUMAN_POLICIES), BAD_CHOICES),
    "action_type": (st.sampled_from(crowdnav_env.config.ACTION_TYPES), BAD_CHOICES),
    "robot_radius": (floats(0.01, 1.5), BAD_NUMBERS),
    "robot_v_pref": (floats(0.05, 3.0), BAD_NUMBERS),
    "human_radius": (floats(0.01, 1.5), BAD_NUMBERS),
    "human_v_pref": (floats(0.05, 3.0), BAD_NUMBERS),
    "gamma": (floats(1e-6, 1.0), BAD_NUMBERS | st.sampled_from([1.0000001, 2.0])),
    "success_reward": (floats(-10.0, 10.0), BAD_REWARD),
    "collision_penalty": (floats(-10.0, 10.0), BAD_REWARD),
    "discomfort_dist": (floats(0.0, 1.0), BAD_NONNEG),
    "discomfort_penalty_factor": (floats(0.0, 10.0), BAD_NONNEG),
    "spawn_max_attempts": (st.integers(1, 3000), BAD_INTS | st.just(0)),
    "orca": (orca_settings(), BAD_ORCA),
}


@st.composite
def env_settings(draw, *, robot_num: bool = False) -> dict:
    """Keyword arguments for ``CrowdNavEnv`` / ``parallel_env``: a random subset of the settings
    with valid values; in about a third of the draws one or two of them (or the time step / limit)
    get an invalid value, or an unknown setting is added."""
    table = dict(SETTINGS)
    if robot_num:
        table["robot_num"] = (st.integers(1, 4), BAD_INTS | st.just(0))
    keys = draw(st.lists(st.sampled_from(sorted(table)), unique=True, max_size=len(table)))
    out = {k: draw(table[k][0]) for k in sorted(keys)}
    # time step and limit: at most ~250 steps so that a full episode fits the wall budget
    if draw(st.integers(0, 4)) > 0:
        out["time_step"] = draw(floats(0.02, 2.0))
        out["time_limit"] = out["time_step"] * draw(st.floats(1.0, 250.0))
    mode = draw(st.integers(0, 8))
    if mode == 0:  # one or two invalid values
        for k in draw(st.lists(st.sampled_from(sorted(table)), min_size=1, max_size=2, unique=True)):
            out[k] = draw(table[k][1])
    elif mode == 1:  # an invalid time step or limit
        which = draw(st.sampled_from(["time_step", "time_limit", "limit_below_step"]))
        if which == "limit_below_step":
            out["time_step"] = draw(floats(0.1, 2.0))
            out["time_limit"] = out["time_step"] * draw(st.floats(0.0, 0.999))
        else:
            out[which] = draw(BAD_NUMBERS)
    elif mode == 2:  # an unknown setting
        out[draw(st.sampled_from(["humn_num", "radius", "dt", "render", "agents"]))] = 1
    return out


# ---------------------------------------------------------------------- contract checks
def assert_finite_obs(obs: dict, space, where: str) -> None:
    assert set(obs) == set(space.spaces) and {"robot", "humans", "mask"} <= set(obs), where
    for k, v in obs.items():
        assert isinstance(v, np.ndarray) and v.dtype == np.float32, (
            f"{where}: obs[{k!r}] is {type(v)} {getattr(v, 'dtype', '')}")
        assert np.all(np.isfinite(v)), f"{where}: non-finite obs[{k!r}] = {v}"
    if not space.contains(obs):
        bad = {
            k: (obs[k][(obs[k] < space[k].low) | (obs[k] > space[k].high)].tolist())
            for k in obs
            if obs[k].shape == space[k].shape
        }
        raise AssertionError(f"{where}: observation outside observation_space: out-of-bounds values {bad}")


class RespawnError(AssertionError):
    """A nonstop human could not be re-spawned: step() raised ConfigError mid-episode."""


def step_or_respawn_error(env, action):
    try:
        return env.step(action)
    except ConfigError as e:
        if "(respawn)" in str(e):
            raise RespawnError(f"step() raised ConfigError mid-episode: {e}") from e
        raise


def run_gym_episode(kwargs: dict, seed: int, respawn_bug_ok: bool = False) -> str:
    """Apply the contract to one draw; returns 'config_error', 'spawn_error' or the end event.

    respawn_bug_ok: count a mid-episode respawn failure of nonstop humans (fixed in 63ceb51, see
    test_nonstop_respawn_never_aborts_an_episode) as an outcome instead of a failure."""
    budget = Budget()
    try:
        env = CrowdNavEnv(**kwargs)
    except ConfigError as e:
        assert str(e), "ConfigError without a message"
        return "config_error"
    try:
        obs, info = env.reset(seed=seed)
    except ConfigError as e:
        assert "could not place" in str(e) or "cannot fit" in str(e), f"reset raised an unexpected ConfigError: {e}"
        budget.check("giving up the spawn")
        return "spawn_error"
    assert_finite_obs(obs, env.observation_space, "reset")
    env.action_space.seed(seed)
    max_steps = env.config.max_steps
    for step in range(1, max_steps + 1):
        try:
            obs, reward, terminated, truncated, info = step_or_respawn_error(env, env.action_space.sample())
        except RespawnError:
            if respawn_bug_ok:
                return "respawn_error (known bug)"
            raise
        where = f"step {step}/{max_steps}"
        assert_finite_obs(obs, env.observation_space, where)
        assert isinstance(reward, float) and math.isfinite(reward), f"{where}: reward {reward!r}"
        assert isinstance(terminated, bool) and isinstance(truncated, bool)
        assert info["event"] in EVENTS
        terms = info["reward_terms"]
        assert all(math.isfinite(t) for t in terms.values()), f"{where}: reward terms {terms}"
        assert math.isclose(sum(terms.values()), reward, rel_tol=1e-9, abs_tol=1e-12)
        if terminated or truncated:
            break
    else:
        raise AssertionError(f"episode did not end within max_steps={max_steps}")
    assert step == max_steps or terminated, f"truncated at step {step} before max_steps={max_steps}"
    budget.check(f"one episode of {kwargs}")
    return info["event"]


# ---------------------------------------------------------------------- the fuzz test
