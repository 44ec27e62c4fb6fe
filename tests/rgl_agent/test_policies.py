"""Policies: make_policy, SB3 predict (single and batched), evaluate_policy, save/load, ORCA."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

import crowdnav_env  # noqa: F401  (registers the ids)
import rgl_agent
from crowdnav_env import CrowdNavConfig
from rgl_agent import POLICY_NAMES, PolicyFileError, load_policy, make_policy
from rgl_agent.policies import POLICY_CLASSES, MPRGLOnestepPolicy, ORCAPolicy, RGLLinearPolicy

LEARNED = [n for n in POLICY_NAMES if n != "orca"]
#: (method, obstacle_nodes) of every method, with obstacle nodes where it can have them
PLANNING_CASES = [(n, False) for n in POLICY_NAMES] + [(n, True) for n in LEARNED
                                                        if POLICY_CLASSES[n].supports_obstacle_nodes]
#: the methods whose single-observation plans run in the NumPy search (rgl_agent.numpy_search)
NUMPY_SEARCH = ("rgl-linear", "mp-rgl-onestep", "mp-rgl-multistep")


@pytest.fixture(scope="module")
def env():
    e = gym.make("CrowdCircle-v0")
    yield e
    e.close()


def _observations(env, n=4, seed=0):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for _ in range(n - 1):
        obs, *_ = env.step(1 + 4 * 5 + 2)
        out.append(obs)
    return out


def test_names_and_unknown_name(env):
    assert POLICY_NAMES == ("orca", "lm-sarl-linear", "rgl-linear", "mp-rgl-onestep", "mp-rgl-multistep", "mp-rgl-rc")
    with pytest.raises(ValueError, match="valid names are.*mp-rgl-multistep"):
        make_policy("sarl", env.observation_space, env.action_space)
    assert set(rgl_agent.__all__) >= {"make_policy", "POLICY_NAMES", "ORCAPolicy", "MPRGLMultistepPolicy"}


def test_planning_settings_of_the_paper_rows(env):
    p = {n: make_policy(n, env.observation_space, env.action_space, seed=0) for n in LEARNED}
    assert (p["mp-rgl-onestep"].depth, p["mp-rgl-onestep"].width) == (1, 81)
    assert (p["mp-rgl-multistep"].depth, p["mp-rgl-multistep"].width) == (2, 2)
    assert {n: q.forward_calls_per_decision for n, q in p.items()} == {
        "lm-sarl-linear": 1, "rgl-linear": 1, "mp-rgl-onestep": 2, "mp-rgl-multistep": 4, "mp-rgl-rc": 4,
    }
    assert (p["mp-rgl-rc"].depth, p["mp-rgl-rc"].width) == (2, 2)
    q = make_policy("mp-rgl-onestep", env.observation_space, env.action_space, depth=3, width=4)
    assert (q.depth, q.width) == (3, 4)
    q.set_planning(depth=2, width=2)
    assert (q.depth, q.width) == (2, 2)


def test_bad_spaces_are_rejected(env):
    with pytest.raises(ValueError, match="observation_space"):
        make_policy("rgl-linear", gym.spaces.Box(-1, 1, (3,)), env.action_space)
    with pytest.raises(ValueError, match="81"):
        make_policy("rgl-linear", env.observation_space, gym.spaces.Discrete(5))


@pytest.mark.parametrize("name", POLICY_NAMES)
def test_predict_single_and_batched(env, name):
    policy = make_policy(name, env.observation_space, env.action_space, seed=0)
    observations = _observations(env)
    singles = []
    for obs in observations:
        action, state = policy.predict(obs, deterministic=True)
        assert state is None and action.shape == () and env.action_space.contains(int(action))
        singles.append(int(action))
    batch = {k: np.stack([o[k] for o in observations]) for k in observations[0]}
    actions, _ = policy.predict(batch, deterministic=True)
    assert actions.shape == (4,) and actions.tolist() == singles
    with pytest.raises(ValueError, match="tuple"):
        policy.predict(env.reset(seed=0))


@pytest.mark.parametrize("name", POLICY_NAMES)
def test_evaluate_policy_on_the_env_and_a_vec_env(name):
    cfg = CrowdNavConfig(time_limit=5.0)  # short episodes keep the test fast
    single = Monitor(gym.make("CrowdCircle-v0", time_limit=5.0))
    policy = make_policy(name, single.observation_space, single.action_space, config=cfg, seed=0)
    rewards, lengths = evaluate_policy(policy, single, n_eval_episodes=2, return_episode_rewards=True)
    assert len(rewards) == 2 and all(1 <= n <= 20 for n in lengths)
    vec = make_vec_env("CrowdCircle-v0", n_envs=2, seed=0, env_kwargs={"time_limit": 5.0}, vec_env_cls=DummyVecEnv)
    mean, std = evaluate_policy(policy, vec, n_eval_episodes=4)
    assert np.isfinite(mean) and np.isfinite(std)
    vec.close()


@pytest.mark.parametrize("kwargs", [{}, {"action_type": "continuous"}])
def test_orca_reaches_the_goal_in_an_empty_crowd(kwargs):
    env = gym.make("CrowdCircle-v0", human_num=0, **kwargs)
    cfg = CrowdNavConfig(human_num=0, **kwargs)
    policy = make_policy("orca", env.observation_space, env.action_space, config=cfg)
    obs, _ = env.reset(seed=3)
    for step in range(120):
        obs, reward, terminated, truncated, info = env.step(policy.predict(obs)[0])
        if terminated or truncated:
            break
    assert info["is_success"] and reward == 1.0
    # straight at 1 m/s for 7 m (28 steps), then slowing down within 1 m of the goal
    assert 32 <= step + 1 <= 34


def test_orca_velocity_avoids_a_human_ahead_and_margin_matters():
    env = gym.make("CrowdCircle-v0", human_num=1, action_type="continuous")
    obs = {
        "robot": np.array([0, -4, 0, 1, 0.3, 0, 4, 1, np.pi / 2], np.float32),
        "humans": np.array([[0.05, -2.8, 0.0, -1.0, 0.3]], np.float32),
        "mask": np.ones(1, np.float32),
    }
    free = ORCAPolicy(env.observation_space, env.action_space).orca_velocity(
        obs["robot"], obs["humans"], np.zeros(1, np.float32))
    np.testing.assert_allclose(free, [0.0, 1.0], atol=1e-5)
    v0 = ORCAPolicy(env.observation_space, env.action_space).predict(obs)[0]
    v2 = ORCAPolicy(env.observation_space, env.action_space, safety_margin=0.2).predict(obs)[0]
    assert v0.shape == (2,) and abs(v0[0]) > 0.05 and not np.allclose(v0, v2)
    with pytest.raises(ValueError, match="safety_margin"):
        ORCAPolicy(env.observation_space, env.action_space, safety_margin=-1.0)


def test_continuous_action_space_gets_the_table_velocity():
    env = gym.make("CrowdCircle-v0", action_type="continuous")
    cfg = CrowdNavConfig(action_type="continuous")
    disc = make_policy(
        "mp-rgl-onestep", gym.make("CrowdCircle-v0").observation_space, gym.spaces.Discrete(81), seed=0, config=cfg
    )
    cont = make_policy("mp-rgl-onestep", env.observation_space, env.action_space, seed=0, config=cfg)
    obs, _ = env.reset(seed=0)
    a = cont.predict(obs)[0]
    np.testing.assert_allclose(a, cont.action_table[int(disc.predict(obs)[0])], atol=1e-6)
    env.step(a)


def test_same_seed_same_policy_and_own_rng(env):
    obs = _observations(env, 1)[0]
    torch.manual_seed(123)
    before = torch.rand(1)
    a = make_policy("mp-rgl-multistep", env.observation_space, env.action_space, seed=7)
    b = make_policy("mp-rgl-multistep", env.observation_space, env.action_space, seed=7)
    torch.manual_seed(123)
    assert torch.rand(1) == before  # building a policy leaves the global RNG alone
    for (ka, va), (kb, vb) in zip(a.state_dict().items(), b.state_dict().items()):
        assert ka == kb and torch.equal(va, vb)
    np.testing.assert_array_equal(a.act(obs, epsilon=0.5), b.act(obs, epsilon=0.5))
    assert a.act(obs, epsilon=0.0)[0] == a.predict(obs)[0]
    c = make_policy("mp-rgl-multistep", env.observation_space, env.action_space, seed=8)
    assert not torch.equal(a.value_net.head[0].weight, c.value_net.head[0].weight)


@pytest.mark.parametrize("name", LEARNED)
def test_explain_returns_visualisation_data(env, name):
    policy = make_policy(name, env.observation_space, env.action_space, seed=0)
    obs = _observations(env, 2)[1]
    info = policy.explain(obs)
    assert info["action"][0] == policy.predict(obs)[0]
    assert info["action_values"].shape == (1, 81)
    assert info["predicted_humans"].shape == (1, policy.depth, 5, 5)
    assert info["forward_calls"] == policy.forward_calls_per_decision
    if name == "lm-sarl-linear":
        np.testing.assert_allclose(info["attention"].sum(-1), 1.0, atol=1e-6)
    else:
        assert info["relation"].shape == (1, 6, 6)
        np.testing.assert_allclose(info["relation"].sum(-1), 1.0, atol=1e-6)
    if name.startswith("mp-rgl"):
        np.testing.assert_allclose(info["motion_relation"].sum(-1), 1.0, atol=1e-6)
    q = policy.value_of_actions(obs)
    torch.testing.assert_close(q, torch.as_tensor(info["action_values"]))


@pytest.mark.parametrize("name", POLICY_NAMES)
def test_save_load_gives_identical_actions(env, name, tmp_path):
    policy = make_policy(name, env.observation_space, env.action_space, seed=0)
    if name == "mp-rgl-onestep":
        policy.set_planning(depth=2, width=3)
    path = tmp_path / f"{name}.safetensors"
    policy.save(path)
    loaded = load_policy(path)
    assert type(loaded) is type(policy) and loaded.settings() == policy.settings()
    assert loaded.config == policy.config
    for obs in _observations(env):
        assert loaded.predict(obs)[0] == policy.predict(obs)[0]
        if name != "orca":
            np.testing.assert_array_equal(loaded.explain(obs)["action_values"], policy.explain(obs)["action_values"])
    assert type(type(policy).load(path)) is type(policy)
    assert not list(tmp_path.glob(".*tmp"))  # the temporary file was renamed away


@pytest.mark.parametrize("name", ["mp-rgl-onestep", "mp-rgl-multistep"])
def test_robot_centric_value_frame_ablation_saves_and_loads(env, name, tmp_path):
    """value_frame="robot-centric" gives MP-RGL RGL-Linear's value network (f_P unchanged); the
    setting travels with the file; a file without it (older saves) loads as the paper's world frame."""
    from rgl_agent.nets import MotionNetwork, MPRGLValueNetwork, RGLLinearValueNetwork

    default = make_policy(name, env.observation_space, env.action_space, seed=0)
    assert isinstance(default.value_net, MPRGLValueNetwork) and default.settings()["value_frame"] == "world"
    policy = make_policy(name, env.observation_space, env.action_space, seed=0, value_frame="robot-centric")
    assert isinstance(policy.value_net, RGLLinearValueNetwork) and isinstance(policy.motion_net, MotionNetwork)
    policy.save(tmp_path / "p.safetensors")
    loaded = load_policy(tmp_path / "p.safetensors")
    assert loaded.settings() == policy.settings() and isinstance(loaded.value_net, RGLLinearValueNetwork)
    for obs in _observations(env):
        assert loaded.predict(obs)[0] == policy.predict(obs)[0]
    with pytest.raises(ValueError, match=r"value_frame must be one of \['world', 'robot-centric'\], got 'robot'"):
        make_policy(name, env.observation_space, env.action_space, value_frame="robot")
    settings = default.settings()
    del settings["value_frame"]
    old = type(default)(env.observation_space, env.action_space, **settings)
    assert isinstance(old.value_net, MPRGLValueNetwork)


def test_config_travels_with_the_file(env, tmp_path):
    cfg = CrowdNavConfig(collision_penalty=-1.0, time_step=0.5)
    p = make_policy("rgl-linear", env.observation_space, env.action_space, config=cfg, seed=0)
    p.save(tmp_path / "p.safetensors")
    q = load_policy(tmp_path / "p.safetensors")
    assert q.config == cfg and q.planner.reward_fn.config.collision_penalty == -1.0 and q.planner.time_step == 0.5


def test_bad_files_give_clear_errors(env, tmp_path):
    from safetensors.torch import load_file, save_file

    policy = make_policy("rgl-linear", env.observation_space, env.action_space, seed=0)
    good = tmp_path / "good.safetensors"
    policy.save(good)
    data = good.read_bytes()

    with pytest.raises(FileNotFoundError, match="missing.safetensors"):
        load_policy(tmp_path / "missing.safetensors")

    truncated = tmp_path / "truncated.safetensors"
    truncated.write_bytes(data[: len(data) // 2])
    with pytest.raises(PolicyFileError, match="truncated.safetensors"):
        load_policy(truncated)

    corrupt = tmp_path / "corrupt.safetensors"
    corrupt.write_bytes(b"\xff" * 8 + data[8:])
    with pytest.raises(PolicyFileError, match="corrupt.safetensors"):
        load_policy(corrupt)

    plain = tmp_path / "plain.safetensors"
    save_file({"w": torch.zeros(2)}, str(plain))
    with pytest.raises(PolicyFileError, match="not an rgl_agent policy file"):
        load_policy(plain)

    with pytest.raises(PolicyFileError, match="holds a 'rgl-linear' policy, not a 'mp-rgl-onestep'"):
        MPRGLOnestepPolicy.load(good)

    from safetensors import safe_open

    with safe_open(str(good), "pt") as f:
        meta = json.loads(f.metadata()["rgl_agent"])
    tensors = load_file(str(good))

    def write(name, meta_changes, tensors=tensors):
        path = tmp_path / name
        save_file(tensors, str(path), metadata={"rgl_agent": json.dumps({**meta, **meta_changes})})
        return path

    with pytest.raises(PolicyFileError, match="weights do not match the 'mp-rgl-onestep'"):
        load_policy(write("wrong_method.safetensors", {"method": "mp-rgl-onestep"}))
    with pytest.raises(PolicyFileError, match="observation layout mismatch for 'humans'"):
        load_policy(
            write("layout.safetensors", {"observation_layout": {**meta["observation_layout"], "humans": ["px", "py"]}})
        )
    with pytest.raises(PolicyFileError, match="format_version"):
        load_policy(write("version.safetensors", {"format_version": 99}))
    with pytest.raises(PolicyFileError, match="invalid config"):
        load_policy(write("config.safetensors", {"config": {**meta["config"], "time_step": -1}}))
    shrunk = {k: (v[:1] if k.endswith("head.0.weight") else v) for k, v in tensors.items()}
    with pytest.raises(PolicyFileError, match="shape mismatches.*head.0.weight"):
        load_policy(write("shapes.safetensors", {}, shrunk))
    assert meta["package_version"] == rgl_agent.__version__ and meta["method"] == "rgl-linear"


def test_zero_humans_and_padded_slots(env):
    obs = _observations(env, 1)[0]
    empty = {**obs, "mask": np.zeros_like(obs["mask"])}
    for name in POLICY_NAMES:
        p = make_policy(name, env.observation_space, env.action_space, seed=0)
        assert env.action_space.contains(int(p.predict(empty)[0]))
    # extra padded slots (a bigger observation space) change no decision
    big_space = crowdnav_env.observation.observation_space(CrowdNavConfig(), 8)
    padded = {
        "robot": obs["robot"],
        "humans": np.concatenate([obs["humans"], np.full((3, 5), 3.0, np.float32)]),
        "mask": np.concatenate([obs["mask"], np.zeros(3, np.float32)]),
    }
    for name in LEARNED:
        small = make_policy(name, env.observation_space, env.action_space, seed=0)
        big = make_policy(name, big_space, env.action_space, seed=0)
        assert big.predict(padded)[0] == small.predict(obs)[0]
        np.testing.assert_allclose(big.explain(padded)["action_values"], small.explain(obs)["action_values"], atol=1e-5)


@pytest.mark.parametrize("name, obstacle_nodes", PLANNING_CASES)
def test_zero_human_slots_plan_the_actions_of_one_masked_slot(env, name, obstacle_nodes):
    """Observations with 0 human slots get the actions of the same observations with one masked slot on
    every path: one observation through ``predict`` (the NumPy search for RGL-Linear and world-frame
    MP-RGL), a batch through ``predict`` and the planner's lean torch path, and the reference path; the
    one-step scores to float32 rounding (a masked slot adds exact zeros, to products of another size)."""
    edge_slots = 3 if obstacle_nodes else 0
    kw = {"obstacle_nodes": True} if obstacle_nodes else {}
    zero, one = (make_policy(name, crowdnav_env.observation.observation_space(CrowdNavConfig(), slots, edge_slots),
                             env.action_space, seed=0, **kw) for slots in (0, 1))
    obs = _observations(env, 4)
    with_slot = {"robot": np.stack([o["robot"] for o in obs]), "humans": np.stack([o["humans"][:1] for o in obs]),
                 "mask": np.zeros((4, 1), np.float32)}
    if obstacle_nodes:  # two edges within 1 m of each robot, one padding row
        near = np.array([[0.5, 0.5, 1.0, 0.5], [-0.5, 0.8, -0.5, 1.5], [9.0, 9.0, 9.0, 9.0]], np.float32)
        with_slot["obstacles"] = with_slot["robot"][:, None, [0, 1, 0, 1]] + near
        with_slot["obstacle_mask"] = np.tile(np.array([1.0, 1.0, 0.0], np.float32), (4, 1))
    without = {**with_slot, "humans": with_slot["humans"][:, :0], "mask": with_slot["mask"][:, :0]}
    for i in range(4):
        single0, single1 = ({k: v[i] for k, v in batch.items()} for batch in (without, with_slot))
        assert zero.predict(single0)[0] == one.predict(single1)[0]
        if name in NUMPY_SEARCH:  # the single observation went through the NumPy search
            assert zero.planner.plan_one(*single0.values()) is not None
    np.testing.assert_array_equal(zero.predict(without)[0], one.predict(with_slot)[0])
    if name == "orca":
        return
    tensors = [{k: torch.as_tensor(v) for k, v in batch.items()} for batch in (without, with_slot)]
    edges = [{k: t[k] for k in ("obstacles", "obstacle_mask") if k in t} for t in tensors]
    for reference in (False, True):
        plan0, plan1 = (policy.planner.plan(t["robot"], t["humans"], t["mask"], reference=reference, **e)
                        for policy, t, e in zip((zero, one), tensors, edges))
        assert torch.equal(plan0.action, plan1.action) and torch.equal(plan0.plan_actions, plan1.plan_actions)
        torch.testing.assert_close(plan0.action_values, plan1.action_values, rtol=0, atol=1e-5)
        assert plan0.predicted_humans.shape[-2] == 0


@pytest.mark.parametrize("name", LEARNED)
def test_a_policy_of_zero_human_slots_saves_and_loads_with_its_space(env, name, tmp_path):
    space = crowdnav_env.observation.observation_space(CrowdNavConfig(), 0)
    policy = make_policy(name, space, env.action_space, seed=0)
    policy.save(tmp_path / "p.safetensors")
    loaded = load_policy(tmp_path / "p.safetensors")
    assert loaded.observation_space["humans"].shape == (0, 5)
    obs = {"robot": _observations(env, 1)[0]["robot"], "humans": np.zeros((0, 5), np.float32),
           "mask": np.zeros(0, np.float32)}
    assert loaded.predict(obs)[0] == policy.predict(obs)[0]


def test_policies_do_not_touch_the_env(env):
    policy = RGLLinearPolicy(env.observation_space, env.action_space, seed=0)
    assert not any(isinstance(v, gym.Env) for v in vars(policy).values())
