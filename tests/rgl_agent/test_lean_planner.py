"""The lean planner paths against the reference path (the modules' own forward), on states
recorded from seeded CrowdCircle-v0 episodes of every shipped method: the same actions exactly,
values within 1e-5, the same forward-call count. Batches go through the torch kernels of
rgl_agent.lean (inference mode); one observation of MP-RGL goes through the NumPy search of
rgl_agent.numpy_search (kernels in rgl_agent.lean_numpy)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import crowdnav_env
import rgl_agent
from rgl_agent.lean import LeanMLP, mlp_layers, node_padding
from rgl_agent.lean_numpy import NumpyMLP, numpy_motion, numpy_value
from rgl_agent.models import RobotKinematics
from rgl_agent.nets import MotionNetwork, MPRGLValueNetwork, RGLLinearValueNetwork, mlp
from rgl_agent.pretrained import PRETRAINED_NAMES, SB3_NAMES, available

SHIPPED = [n for n in PRETRAINED_NAMES if (n == "orca" or available()[n]) and n not in SB3_NAMES]
PLANNERS = [n for n in SHIPPED if n != "orca"]
MP_RGL = ["mp-rgl-onestep", "mp-rgl-multistep"]
NUMPY_SEARCH = ["rgl-linear", *MP_RGL]  # the methods whose single-observation plans run in NumPy
EPISODE_SEEDS = (0, 1)
MAX_STEPS = 30


@pytest.fixture(scope="module")
def recorded_states() -> dict[str, np.ndarray]:
    """Observations of two seeded episodes (at most MAX_STEPS steps) driven by each of the five
    shipped methods, stacked into one batch."""
    obs_list = []
    for name in SHIPPED:
        policy = rgl_agent.load_pretrained(name, seed=None if name == "orca" else 0)  # orca has no training seeds
        action_type = "continuous" if name == "orca" else "discrete"
        env = gym.make("CrowdCircle-v0", action_type=action_type)
        for seed in EPISODE_SEEDS:
            obs, _ = env.reset(seed=seed)
            for _ in range(MAX_STEPS):
                obs_list.append(obs)
                action, _ = policy.predict(obs, deterministic=True)
                obs, _, terminated, truncated, _ = env.step(action)
                if terminated or truncated:
                    break
        env.close()
    return {k: np.stack([o[k] for o in obs_list]) for k in ("robot", "humans", "mask")}


@pytest.fixture(scope="module")
def policies():
    return {name: rgl_agent.load_pretrained(name, seed=0) for name in PLANNERS}


def _both(policy, batch, **kw):
    lean = policy.plan(batch, **kw)
    ref = policy.planner.plan(*policy.observation_tensors(batch), reference=True, **kw)
    return lean, ref


def _assert_same(lean, ref):
    torch.testing.assert_close(lean.action, ref.action, rtol=0, atol=0)
    torch.testing.assert_close(lean.plan_actions, ref.plan_actions, rtol=0, atol=0)
    torch.testing.assert_close(lean.action_values, ref.action_values, rtol=0, atol=1e-5)
    torch.testing.assert_close(lean.planned_values, ref.planned_values, rtol=0, atol=1e-5, equal_nan=True)
    torch.testing.assert_close(lean.predicted_humans, ref.predicted_humans, rtol=0, atol=1e-5)
    assert lean.forward_calls == ref.forward_calls


def test_recorded_states_cover_several_episodes(recorded_states):
    assert recorded_states["robot"].shape[0] >= 5 * len(EPISODE_SEEDS) * 5
    assert recorded_states["humans"].shape[1:] == (5, 5)


@pytest.mark.parametrize("name", PLANNERS)
def test_lean_batched_plan_equals_reference_on_recorded_states(name, policies, recorded_states):
    _assert_same(*_both(policies[name], recorded_states))


@pytest.mark.parametrize("name", PLANNERS)
def test_lean_single_observation_plans_equal_reference(name, policies, recorded_states):
    policy = policies[name]
    for i in range(0, recorded_states["robot"].shape[0], 7):
        one = {k: v[i] for k, v in recorded_states.items()}
        _assert_same(*_both(policy, one))
        ref_action = policy.planner.plan(*policy.observation_tensors(one), reference=True).action
        assert int(policy.predict(one, deterministic=True)[0]) == int(ref_action[0])


@pytest.mark.parametrize("name", PLANNERS)
def test_lean_plan_equals_reference_with_padded_slots(name, policies, recorded_states):
    padded = {k: v[::3].copy() for k, v in recorded_states.items()}
    padded["mask"][:, 3:] = 0.0
    padded["humans"][:, 3:] = [7.0, -7.0, 3.0, 3.0, 0.9]  # garbage in padded slots changes nothing
    _assert_same(*_both(policies[name], padded))


@pytest.mark.parametrize("name", ["mp-rgl-onestep", "mp-rgl-multistep"])
def test_lean_plan_equals_reference_for_deeper_and_wider_searches(name, policies, recorded_states):
    few = {k: v[::11] for k, v in recorded_states.items()}
    _assert_same(*_both(policies[name], few, depth=3, width=3))
    _assert_same(*_both(policies[name], few, depth=2, width=81))


def test_lean_plan_equals_reference_with_no_real_human(policies, recorded_states):
    empty = {k: v[:4].copy() for k, v in recorded_states.items()}
    empty["mask"][:] = 0.0
    for policy in policies.values():
        _assert_same(*_both(policy, empty))


def test_lean_kernels_equal_the_modules_forward():
    torch.manual_seed(3)
    value, motion = MPRGLValueNetwork(), MotionNetwork()
    planner = rgl_agent.Planner(value, rgl_agent.LearnedModel(motion, "holonomic", 0.25),
                                crowdnav_env.RewardFunction.from_config(crowdnav_env.CrowdNavConfig()),
                                crowdnav_env.action_table("holonomic", 1.0), 0.97)
    lean_v, lean_m = planner._lean_evaluators()
    robot, humans = torch.randn(3, 7, 9), torch.randn(3, 4, 5)
    mask = torch.tensor([[1.0, 1.0, 1.0, 1.0], [1.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 0.0]])
    with torch.inference_mode():
        pad = node_padding(mask)
        torch.testing.assert_close(lean_v(robot, humans, pad), value(robot, humans, mask), rtol=0, atol=1e-5)
        torch.testing.assert_close(lean_m(robot[:, 0], humans, mask, pad), motion(robot[:, 0], humans, mask)[0],
                                   rtol=0, atol=1e-5)
        assert node_padding(torch.ones(2, 3)) is None


def test_lean_mlp_reads_the_current_weights_and_rejects_other_layers():
    torch.manual_seed(0)
    seq = mlp(4, [8, 3], last_relu=True)
    lean = LeanMLP(seq)
    x = torch.randn(5, 4)
    with torch.no_grad():
        seq[0].weight.mul_(2.0)  # an in-place update, as an optimiser step makes
        torch.testing.assert_close(lean(x.clone()), seq(x), rtol=0, atol=0)
    assert [relu for _, relu in mlp_layers(seq)] == [True, True]
    with pytest.raises(ValueError, match="Linear layers"):
        mlp_layers(torch.nn.Sequential(torch.nn.Linear(2, 2), torch.nn.Tanh()))


def test_reference_flag_is_validated(policies):
    planner = policies["rgl-linear"].planner
    with pytest.raises(TypeError, match="reference must be True or False"):
        planner.plan(torch.zeros(1, 9), torch.zeros(1, 5, 5), torch.ones(1, 5), reference="yes")


# ---------------------------------------------------------------------- the NumPy single-observation search
def _singles(states, step):
    return [{k: v[i] for k, v in states.items()} for i in range(0, states["robot"].shape[0], step)]


def test_rgl_linear_and_mp_rgl_planners_have_the_numpy_search(policies):
    for name, policy in policies.items():
        assert (policy.planner._numpy_search() is not None) == (name in NUMPY_SEARCH), name


@pytest.mark.parametrize("name", NUMPY_SEARCH)
def test_numpy_single_observation_plans_equal_reference_with_padded_slots(name, policies, recorded_states):
    padded = {k: v[::5].copy() for k, v in recorded_states.items()}
    padded["mask"][:, 2:] = 0.0
    padded["humans"][:, 2:] = [7.0, -7.0, 3.0, 3.0, 0.9]  # garbage in padded slots changes nothing
    for one in _singles(padded, 1):
        _assert_same(*_both(policies[name], one))


@pytest.mark.parametrize("name", NUMPY_SEARCH)
def test_numpy_single_observation_plans_equal_reference_with_no_real_human(name, policies, recorded_states):
    for one in _singles({k: v[:3].copy() for k, v in recorded_states.items()}, 1):
        one["mask"][:] = 0.0
        _assert_same(*_both(policies[name], one))
        _assert_same(*_both(policies[name], one, depth=3, width=2))


@pytest.mark.parametrize("name", NUMPY_SEARCH)
def test_numpy_single_observation_deeper_and_wider_searches_equal_reference(name, policies, recorded_states):
    for one in _singles(recorded_states, 23):
        _assert_same(*_both(policies[name], one, depth=3, width=3))
        lean, ref = _both(policies[name], one, depth=2, width=81)  # 6561 states at level 1: chunked value calls
        _assert_same(lean, ref)
        assert lean.forward_calls == policies[name].planner.calls_per_decision(2, 81) > 3


def test_numpy_search_follows_in_place_updates_and_moved_parameter_storage(recorded_states):
    policy = rgl_agent.load_pretrained("mp-rgl-multistep", seed=0)
    ones = _singles(recorded_states, 17)
    assert policy.planner._numpy_search() is not None
    with torch.no_grad():  # an optimiser step: in place, seen through the NumPy views
        for p in policy.value_net.head.parameters():
            p.mul_(1.5)
        lin = policy.motion_net.head[0]  # the fused trainer's param.data = other storage
        lin.weight.data = lin.weight.detach().clone() * 0.5
    for one in ones:
        _assert_same(*_both(policy, one))


@pytest.mark.parametrize("action_type", ["discrete", "continuous"])
def test_numpy_predict_equals_the_tensor_path(action_type, recorded_states):
    env = gym.make("CrowdCircle-v0", action_type=action_type)
    policy = rgl_agent.make_policy("mp-rgl-multistep", env.observation_space, env.action_space, seed=3,
                                   config=crowdnav_env.CrowdNavConfig(action_type=action_type))
    for one in _singles(recorded_states, 9):
        fast, _ = policy.predict(one, deterministic=True)
        batch = {k: v[None] for k, v in one.items()}
        tensor_path = policy.predict(batch, deterministic=True)[0][0]  # a batch of one: the tensor path
        ref = policy._to_env_actions(policy.planner.plan(*policy.observation_tensors(one), reference=True).action)
        assert fast.shape == tensor_path.shape and fast.dtype == tensor_path.dtype
        np.testing.assert_array_equal(fast, tensor_path)
        np.testing.assert_array_equal(fast, ref.numpy()[0])


@pytest.mark.parametrize("init", ["xavier", "normal"])
@pytest.mark.parametrize("n", [0, 1, 5, 20])
def test_numpy_kernels_equal_the_modules_forward(init, n):
    torch.manual_seed(n)
    value, motion = MPRGLValueNetwork(), MotionNetwork()
    for net in (value, motion):
        net.graph.init_relation_weights(init)  # normal: std 1, large logits (the softmax's max shift matters)
    robot, humans = torch.randn(2, 6, 9), 2.0 * torch.randn(2, max(n, 1), 5)
    mask = torch.ones(2, max(n, 1)) if n else torch.zeros(2, 1)
    nv, nm = numpy_value(value), numpy_motion(motion)
    with torch.no_grad():
        want_v = value(robot, humans, mask)
        want_m = torch.stack([motion(robot[:, i], humans, mask)[0] for i in range(6)], dim=1)[:, :, :n]
    got_v = nv(robot.numpy(), humans.numpy()[:, :n])
    got_m = nm(robot.numpy(), humans.numpy()[:, :n])
    assert got_v.shape == (2, 6) and got_m.shape == (2, 6, n, 5)
    torch.testing.assert_close(torch.from_numpy(got_v), want_v, rtol=0, atol=1e-5)
    torch.testing.assert_close(torch.from_numpy(got_m), want_m, rtol=0, atol=1e-5)


@pytest.mark.parametrize("unicycle", [False, True])
@pytest.mark.parametrize("n", [0, 1, 5])
def test_numpy_rgl_linear_kernel_equals_the_module_forward(unicycle, n):
    torch.manual_seed(10 + n)
    value = RGLLinearValueNetwork(unicycle=unicycle)
    robot, humans = 2.0 * torch.randn(2, 6, 9), 2.0 * torch.randn(2, max(n, 1), 5)
    mask = torch.ones(2, max(n, 1)) if n else torch.zeros(2, 1)
    with torch.no_grad():
        want = value(robot, humans, mask)
    got = numpy_value(value)(robot.numpy(), humans.numpy()[:, :n])
    torch.testing.assert_close(torch.from_numpy(got), want, rtol=0, atol=1e-5)


def test_numpy_mlp_splits_large_products_into_row_blocks_with_the_same_result():
    torch.manual_seed(1)
    seq = mlp(32, [100, 100, 1])
    x = torch.randn(300, 32)  # 300 x 100 x 100 multiply-adds: 12 row blocks under OpenBLAS's threading bound
    with torch.no_grad():
        torch.testing.assert_close(torch.from_numpy(NumpyMLP(seq)(x.numpy())), seq(x), rtol=0, atol=1e-5)
        torch.testing.assert_close(torch.from_numpy(NumpyMLP(seq)(x[:2].numpy())), seq(x[:2]), rtol=0, atol=1e-5)


def test_numpy_kernel_reports_parameters_that_left_float32_cpu():
    motion = MotionNetwork()
    kernel = numpy_motion(motion)
    assert kernel.refresh() is True
    motion.double()
    assert kernel.refresh() is False
    assert numpy_motion(motion) is None and numpy_value(MPRGLValueNetwork().double()) is None


@pytest.mark.parametrize("kinematics", ["holonomic", "unicycle"])
def test_robot_step_numpy_equals_the_torch_step(kinematics):
    rng = np.random.default_rng(0)
    robot = rng.uniform(-3.0, 3.0, (4, 9)).astype(np.float32)
    robot[:, 7] = [1.0, 0.5, 1.0, 2.0]  # v_pref below and above the table's speeds
    actions = crowdnav_env.action_table(kinematics, 1.0).astype(np.float32)
    kin = RobotKinematics(kinematics, 0.25)
    want_next, want_vel = kin.step(torch.from_numpy(robot), torch.from_numpy(actions))
    got_next, got_vel = kin.step_numpy(robot, actions)
    atol = 0.0 if kinematics == "holonomic" else 1e-6  # cos / sin may differ in the last bit
    torch.testing.assert_close(torch.from_numpy(got_next), want_next, rtol=0, atol=atol)
    torch.testing.assert_close(torch.from_numpy(got_vel), want_vel, rtol=0, atol=atol)
