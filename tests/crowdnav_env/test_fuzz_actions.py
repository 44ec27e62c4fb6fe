"""Action fuzzing: random, extreme, NaN, inf, wrongly shaped and wrongly typed actions.

Contract, for the Gymnasium env (discrete and continuous, holonomic and unicycle) and the
PettingZoo env: ``step(action)`` either makes a valid step (finite observation inside
``observation_space``, finite reward, finite simulator state) or raises ``ValueError`` whose
message says it is about the action; a rejected action changes nothing (clock, positions,
velocities, RNG-driven state) and the env keeps working with valid actions afterwards.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from crowdnav_env.gym_env import CrowdNavEnv
from crowdnav_env.parallel_env import CrowdNavParallelEnv

EXAMPLES = int(os.environ.get("FUZZ_EXAMPLES", "40"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow], print_blob=True)

KINDS = [("discrete", "holonomic"), ("discrete", "unicycle"), ("continuous", "holonomic"), ("continuous", "unicycle")]

# ---------------------------------------------------------------------- action strategies
EXTREME_FLOATS = st.sampled_from(
    [
        0.0,
        -0.0,
        1.0,
        -1.0,
        1.0 + 1e-7,
        -1.0 - 1e-7,
        1.0 + 1e-3,
        2.0,
        1e300,
        -1e300,
        5e-324,
        float("nan"),
        float("inf"),
        -float("inf"),
    ]
)
ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True) | EXTREME_FLOATS
DTYPES = st.sampled_from(
    [np.float16, np.float32, np.float64, np.int8, np.int32, np.int64, np.uint8, np.uint64, np.bool_, np.complex64]
)


def arrays_of_any_dtype() -> st.SearchStrategy:
    shapes = st.sampled_from([(), (1,), (2,), (3,), (0,), (2, 1), (1, 2), (2, 2), (81,)])
    return st.one_of(
        hnp.arrays(np.float64, shapes, elements=ANY_FLOAT),
        hnp.arrays(np.float32, shapes, elements=st.floats(width=32, allow_nan=True, allow_infinity=True)),
        DTYPES.flatmap(lambda dt: hnp.arrays(dt, shapes)),
    )


JUNK = st.sampled_from(
    [
        None,
        "3",
        "up",
        b"\x01",
        {},
        {"robot_0": 1},
        [],
        [1, 2, 3],
        [[1.0, 2.0], [3.0]],
        [0.5, None],
        (0.1, 0.2),
        1j,
        [1j, 0.0],
        object(),
        slice(1),
        True,
        False,
        torch.tensor([0.1, 0.2]),
        torch.tensor(3),
        torch.tensor([float("nan"), 0.0]),
        np.array(["0.1", "0.2"]),
        np.array([0.1, 0.2], dtype=object),
    ]
)


def any_action(space) -> st.SearchStrategy:
    """Mostly garbage, sometimes a valid sample of ``space`` (so that episodes advance)."""
    valid = st.integers(0, 2**31 - 1).map(lambda s: (space.seed(s), space.sample())[1])
    ints = st.integers(-(2**70), 2**70) | st.sampled_from([-1, 0, 80, 81, 2**63, -(2**63)])
    scalars = (
        ints
        | ANY_FLOAT
        | st.builds(lambda x: np.float32(x), st.floats(width=32))
        | st.builds(np.int64, st.integers(-5, 90))
    )
    return st.one_of(valid, valid, valid, scalars, arrays_of_any_dtype(), JUNK)


# ---------------------------------------------------------------------- checks
def sim_state(sim) -> tuple:
    """Everything a step changes, as plain copies (for 'a rejected action changed nothing')."""
    out = [sim.step_count, sim.robot_active.copy()]
    for agents in (sim.robots, sim.humans):
        out += [agents.position.copy(), agents.velocity.copy(), agents.theta.copy(), agents.goal.copy()]
    return tuple(out)


def assert_same_state(a: tuple, b: tuple) -> None:
    assert a[0] == b[0], f"a rejected action advanced the clock ({a[0]} -> {b[0]})"
    for x, y in zip(a[1:], b[1:]):
        np.testing.assert_array_equal(x, y, err_msg="a rejected action changed the simulator state")


def assert_finite_state(sim, where: str) -> None:
    for name, agents in (("robots", sim.robots), ("humans", sim.humans)):
        for field in ("position", "velocity", "theta", "goal", "radius", "v_pref"):
            v = getattr(agents, field)
            assert np.all(np.isfinite(v)), f"{where}: non-finite {name}.{field}: {v}"


def assert_valid_obs(obs: dict, space, where: str) -> None:
    for k, v in obs.items():
        assert np.all(np.isfinite(v)), f"{where}: non-finite obs[{k!r}]"
    if not space.contains(obs):
        bad = {k: obs[k][(obs[k] < space[k].low) | (obs[k] > space[k].high)].tolist() for k in obs}
        raise AssertionError(f"{where}: observation outside observation_space: {bad}")


def try_step(env, action, where: str) -> tuple | None:
    """One step of the Gymnasium env under the contract; None when the action was rejected."""
    before = sim_state(env.sim)
    try:
        obs, reward, terminated, truncated, info = env.step(action)
    except ValueError as e:
        assert "action" in str(e), f"{where}: ValueError that does not say it is about the action: {e}"
        assert_same_state(before, sim_state(env.sim))
        return None
    # anything else (TypeError, RuntimeWarning turned error, ...) propagates and fails the test
    assert_valid_obs(obs, env.observation_space, where)
    assert isinstance(reward, float) and math.isfinite(reward), f"{where}: reward {reward!r}"
    assert_finite_state(env.sim, where)
    return obs, reward, terminated, truncated, info


# ---------------------------------------------------------------------- Gymnasium env
_ENVS: dict[tuple[str, str], CrowdNavEnv] = {}


def gym_env(action_type: str, kinematics: str) -> CrowdNavEnv:
    key = (action_type, kinematics)
    if key not in _ENVS:  # built once per kind: building is the slow part, resets are cheap
        _ENVS[key] = CrowdNavEnv(action_type=action_type, kinematics=kinematics, human_num=5)
    return _ENVS[key]


@pytest.mark.parametrize("action_type, kinematics", KINDS)
@FUZZ
@given(data=st.data(), seed=st.integers(0, 2**32 - 1))
def test_fuzz_actions_gym(action_type, kinematics, data, seed):
    env = gym_env(action_type, kinematics)
    env.reset(seed=seed)
    valid = 0
    for i in range(data.draw(st.integers(1, 40), label="n_actions")):
        action = data.draw(any_action(env.action_space), label=f"action {i}")
        r = try_step(env, action, f"action {i} = {action!r}")
        if r is not None:
            valid += 1
            if r[2] or r[3]:
                env.reset(seed=seed + i + 1)
    # still usable after whatever was rejected
    env.action_space.seed(seed)
    assert try_step(env, env.action_space.sample(), "valid action after the fuzzed ones") is not None


COMMON_BAD = [np.nan, np.inf, -np.inf, None, "up", [], [[0.1], [0.2]], np.zeros((2, 2)), np.zeros(3), np.zeros(0),
              np.array([np.nan, 0.0]), np.array([0.0, np.inf])]
BAD = {
    "discrete": COMMON_BAD + [81, -1, 2**64, 0.5, 80.5, np.float32(np.nan), np.array([3, 4]), True, np.bool_(False)],
    "continuous": COMMON_BAD
    + [0.5, 3, np.array([0.0, 2.0]), np.array([-1.01, 0.0]), np.array([1e300, 0.0]), np.array([[0.1, 0.2]])],
}


@pytest.mark.parametrize(
    "action_type, kinematics, bad",
    [(t, k, b) for t, k in KINDS for b in BAD[t]],
    ids=lambda v: repr(v)[:30],
)
def test_bad_actions_are_rejected_and_change_nothing(action_type, kinematics, bad):
    env = CrowdNavEnv(action_type=action_type, kinematics=kinematics)
    env.reset(seed=1)
    env.step(env.action_space.sample())  # mid-episode, with non-zero velocities
    assert try_step(env, bad, f"bad action {bad!r}") is None, f"{bad!r} was accepted by a {action_type} env"
    assert try_step(env, env.action_space.sample(), "valid action after a rejected one") is not None


@pytest.mark.parametrize(
    "junk",
    [{}, {"a": 1}, 1j, [1j, 0.0], object(), slice(1), "ab", ["a", "b"], [[1.0, 2.0], [3.0]], b"\x01"],
    ids=repr,
)
@pytest.mark.parametrize("action_type", ["discrete", "continuous"])
def test_non_numeric_actions_give_a_clear_value_error(action_type, junk):
    """Not a number at all: a ValueError naming the action, never numpy's TypeError."""
    env = CrowdNavEnv(action_type=action_type)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(junk)
    env.step(env.action_space.sample())


@pytest.mark.parametrize("kinematics", ["holonomic", "unicycle"])
def test_edge_of_box_keeps_observations_in_space(kinematics):
    """Commands at the Box edge plus the accepted float32 tolerance (1 + 9e-7) for a whole
    episode: speeds must stay within the observation space's bound."""
    env = CrowdNavEnv(action_type="continuous", kinematics=kinematics, human_num=0, time_limit=10.0)
    env.reset(seed=0)
    edge = 1.0 + 9e-7
    for action in [np.array([edge, 0.0]), np.array([0.0, edge]), np.array([edge, edge]), np.array([-edge, -edge])]:
        env.reset(seed=0)
        for _ in range(10):
            r = try_step(env, action, f"edge action {action.tolist()}")
            assert r is not None
            if r[2] or r[3]:
                break


# ---------------------------------------------------------------------- PettingZoo env
_PENVS: dict[str, CrowdNavParallelEnv] = {}


def par_env(action_type: str) -> CrowdNavParallelEnv:
    if action_type not in _PENVS:
        _PENVS[action_type] = CrowdNavParallelEnv(robot_num=3, human_num=4, action_type=action_type)
    return _PENVS[action_type]


@pytest.mark.parametrize("action_type", ["discrete", "continuous"])
@FUZZ
@given(data=st.data(), seed=st.integers(0, 2**32 - 1))
def test_fuzz_actions_parallel(action_type, data, seed):
    env = par_env(action_type)
    env.reset(seed=seed)
    space = env.action_space("robot_0")
    for i in range(data.draw(st.integers(1, 25), label="n_steps")):
        if not env.agents:
            env.reset(seed=seed + i + 1)
        names = data.draw(
            st.one_of(
                st.just(list(env.agents)), st.just(list(env.agents)),
                st.lists(st.sampled_from(env.possible_agents + ["robot_9", "human_0", 0]), unique=True, max_size=4),
            ),
            label="names",
        )
        actions = {a: data.draw(any_action(space), label=f"step {i} {a}") for a in names}
        before = sim_state(env.sim)
        where = f"step {i}, actions {actions!r}"
        try:
            obs, rewards, terms, truncs, infos = env.step(actions)
        except ValueError as e:
            msg = str(e)
            assert "action" in msg or "agent" in msg, f"{where}: unclear ValueError {msg}"
            assert_same_state(before, sim_state(env.sim))
            continue
        for a, o in obs.items():
            assert_valid_obs(o, env.observation_space(a), f"{where} ({a})")
            assert math.isfinite(rewards[a])
        assert_finite_state(env.sim, where)
    if not env.agents:
        env.reset(seed=seed)
    obs, *_ = env.step({a: space.sample() for a in env.agents})  # still usable


# ---------------------------------------------------------------------- PettingZoo AEC env
@pytest.mark.parametrize("action_type", ["discrete", "continuous"])
@pytest.mark.parametrize("bad", [np.nan, None, "up", np.zeros(3), 81, np.array([np.inf, 0.0])], ids=repr)
def test_aec_env_rejects_bad_actions_and_goes_on(action_type, bad):
    """crowdnav_env.env() (parallel_to_aec): a bad action of the last robot of a cycle raises a
    ValueError naming it, the simulator does not move, and the cycle can be completed."""
    env = crowdnav_env_aec(action_type)
    env.reset(seed=0)
    space = env.action_space("robot_0")
    env.step(space.sample())  # robot_0's action is buffered
    assert env.agent_selection == "robot_1"
    before = sim_state(env.unwrapped.sim)
    with pytest.raises(ValueError, match="robot_1"):
        env.step(bad)
    assert_same_state(before, sim_state(env.unwrapped.sim))
    assert env.agent_selection == "robot_1"
    env.step(space.sample())  # the cycle completes: one simulator step
    assert env.unwrapped.sim.step_count == 1
    assert_finite_state(env.unwrapped.sim, "after the cycle")


def crowdnav_env_aec(action_type: str):
    import crowdnav_env

    return crowdnav_env.env(robot_num=2, human_num=3, action_type=action_type)
