"""The SB3 features extractors: SB3 builds every algorithm with them; padding, order and crowd size."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from stable_baselines3 import A2C, DQN, PPO, SAC, TD3

import crowdnav_env  # noqa: F401  (registers the ids)
from rgl_agent.sb3 import AttentionExtractor, RelationalGraphExtractor
from rgl_agent.sb3.extractors import obstacle_features

EXTRACTORS = [RelationalGraphExtractor, AttentionExtractor]


def _obs(env: gym.Env, seed: int = 3, steps: int = 4) -> dict[str, np.ndarray]:
    """A real mid-episode observation (humans moving): a few steps straight at the goal."""
    obs, _ = env.reset(seed=seed)
    for _ in range(steps):
        action = 1 + 4 * 5 + 2 if isinstance(env.action_space, spaces.Discrete) else np.float32([0.0, 0.5])
        obs, *_ = env.step(action)
    return obs


def _batch(obs: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
    return {k: torch.as_tensor(v)[None] for k, v in obs.items()}


def _pad(obs: dict[str, np.ndarray], slots: int, fill: np.ndarray) -> dict[str, np.ndarray]:
    n = obs["humans"].shape[0]
    humans = np.concatenate([obs["humans"], fill[: slots - n]]).astype(np.float32)
    mask = np.concatenate([obs["mask"], np.zeros(slots - n, np.float32)])
    return {"robot": obs["robot"], "humans": humans, "mask": mask}


def _space(slots: int, obstacles: int = 0) -> spaces.Dict:
    d = {
        "robot": spaces.Box(-np.inf, np.inf, (9,), np.float32),
        "humans": spaces.Box(-np.inf, np.inf, (slots, 5), np.float32),
        "mask": spaces.Box(0.0, 1.0, (slots,), np.float32),
    }
    if obstacles:
        d["obstacles"] = spaces.Box(-np.inf, np.inf, (obstacles, 4), np.float32)
        d["obstacle_mask"] = spaces.Box(0.0, 1.0, (obstacles,), np.float32)
    return spaces.Dict(d)


@pytest.mark.parametrize("extractor", EXTRACTORS, ids=lambda c: c.__name__)
@pytest.mark.parametrize(
    ("algo", "action_type", "kwargs"),
    [
        (PPO, "discrete", {"n_steps": 16, "batch_size": 16}),
        (A2C, "discrete", {"n_steps": 8}),
        (DQN, "discrete", {"buffer_size": 100, "learning_starts": 8}),
        (SAC, "continuous", {"buffer_size": 100, "learning_starts": 8}),
        (TD3, "continuous", {"buffer_size": 100, "learning_starts": 8}),
    ],
    ids=["ppo", "a2c", "dqn", "sac", "td3"],
)
def test_sb3_builds_learns_and_predicts_valid_actions_with_extractor(extractor, algo, action_type, kwargs):
    env = gym.make("CrowdCircle-v0", action_type=action_type)
    model = algo("MultiInputPolicy", env, seed=0, device="cpu", policy_kwargs={"features_extractor_class": extractor},
                 **kwargs)
    model.learn(32)
    action, _ = model.predict(_obs(env), deterministic=True)
    assert env.action_space.contains(action.astype(env.action_space.dtype) if action_type == "continuous"
                                     else int(action))


@pytest.mark.parametrize("extractor", EXTRACTORS, ids=lambda c: c.__name__)
def test_output_is_invariant_to_the_order_of_humans(extractor):
    env = gym.make("CrowdCircle-v0")
    obs = _obs(env)
    torch.manual_seed(0)
    ex = extractor(env.observation_space)
    perm = np.array([3, 0, 4, 1, 2])
    shuffled = {**obs, "humans": obs["humans"][perm], "mask": obs["mask"][perm]}
    with torch.no_grad():
        a, b = ex(_batch(obs)), ex(_batch(shuffled))
    torch.testing.assert_close(a, b, atol=1e-6, rtol=0)
    assert not torch.equal(ex(_batch(obs)), ex(_batch({**obs, "humans": obs["humans"] * 1.1})))  # humans do matter


@pytest.mark.parametrize("extractor", EXTRACTORS, ids=lambda c: c.__name__)
def test_values_in_padded_slots_do_not_change_the_output_at_all(extractor):
    env = gym.make("CrowdCircle-v0")
    obs = _obs(env)
    torch.manual_seed(0)
    ex = extractor(_space(9))
    rng = np.random.default_rng(0)
    zeros = _pad(obs, 9, np.zeros((4, 5)))
    garbage = _pad(obs, 9, rng.normal(0, 1e6, (4, 5)))
    nonfinite = _pad(obs, 9, np.array([[np.nan] * 5, [np.inf] * 5, [-np.inf] * 5, [1e30] * 5]))
    with torch.no_grad():
        ref = ex(_batch(zeros))
        assert torch.isfinite(ref).all()
        assert torch.equal(ex(_batch(garbage)), ref)
        assert torch.equal(ex(_batch(nonfinite)), ref)


def test_relational_graph_with_no_human_reduces_to_the_robot_node_alone():
    """0 humans: A's robot row is [1, 0], so H1 = relu(x W0) + x and H2 = relu(H1 W1) + H1 on the
    robot embedding x = f_r(self features) alone."""
    env = gym.make("CrowdCircle-v0", human_num=0)
    obs, _ = env.reset(seed=0)
    assert env.observation_space["humans"].shape == (1, 5) and obs["mask"].sum() == 0
    torch.manual_seed(0)
    ex = RelationalGraphExtractor(env.observation_space)
    batch = _batch(obs)
    with torch.no_grad():
        out = ex(batch)
        self_f = ex.entities(batch)["self"]
        torch.testing.assert_close(self_f[0, :2], torch.tensor([8.0, 1.0]))  # distance to goal 8 m, v_pref 1 m/s
        x = ex.f_r(self_f)
        h1 = torch.relu(x @ ex.w[0]) + x
        h2 = torch.relu(h1 @ ex.w[1]) + h1
    torch.testing.assert_close(out, h2, atol=1e-6, rtol=0)


@pytest.mark.parametrize("extractor", EXTRACTORS, ids=lambda c: c.__name__)
@pytest.mark.parametrize("obstacles", [0, 3])
def test_zero_human_slots_give_the_features_of_one_masked_slot(extractor, obstacles):
    """humans (B, 0, 5): the features of the same observations with one masked slot, to float32 rounding
    (the masked node adds exact zeros, to products of another size)."""
    g = torch.Generator().manual_seed(1)
    robot = torch.randn(4, 9, generator=g)
    robot[:, 4] = 0.3
    one = {"robot": robot, "humans": torch.randn(4, 1, 5, generator=g), "mask": torch.zeros(4, 1)}
    if obstacles:
        one["obstacles"] = torch.randn(4, obstacles, 4, generator=g)
        one["obstacle_mask"] = torch.tensor([[1.0, 0.0, 1.0]]).expand(4, obstacles)
    zero = {**one, "humans": one["humans"][:, :0], "mask": one["mask"][:, :0]}
    torch.manual_seed(0)
    ex0 = extractor(_space(0, obstacles))
    torch.manual_seed(0)
    ex1 = extractor(_space(1, obstacles))
    with torch.no_grad():
        torch.testing.assert_close(ex0(zero), ex1(one), rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("extractor", EXTRACTORS, ids=lambda c: c.__name__)
def test_twenty_humans_and_a_batch_give_finite_features_of_the_declared_size(extractor):
    env = gym.make("CrowdCircle-v0", human_num=20)
    o1, o2 = _obs(env, seed=1, steps=2), _obs(env, seed=2, steps=2)
    ex = extractor(env.observation_space)
    batch = {k: torch.as_tensor(np.stack([o1[k], o2[k]])) for k in o1}
    out = ex(batch)
    assert out.shape == (2, ex.features_dim) and torch.isfinite(out).all()
    torch.testing.assert_close(out[1:], ex(_batch(o2)), atol=1e-6, rtol=0)  # batch rows are independent


@pytest.mark.parametrize("extractor", EXTRACTORS, ids=lambda c: c.__name__)
@pytest.mark.parametrize("obstacles", [0, 3])
def test_gradients_reach_every_parameter(extractor, obstacles):
    env = gym.make("CrowdCircle-v0")
    obs = _obs(env)
    batch = _batch(obs)
    if obstacles:
        batch["obstacles"] = torch.tensor([[[-1.0, 2.0, 1.0, 2.0], [2.0, -3.0, 2.0, -1.0], [0.0, 0.0, 0.0, 0.0]]])
        batch["obstacle_mask"] = torch.tensor([[1.0, 1.0, 0.0]])
    ex = extractor(_space(5, obstacles))
    ex(batch).square().sum().backward()
    for name, p in ex.named_parameters():
        if name == "attention.2.bias":  # a constant added to every score: the softmax ignores it
            continue
        assert p.grad is not None and p.grad.abs().sum() > 0, name


@pytest.mark.parametrize("extractor", EXTRACTORS, ids=lambda c: c.__name__)
def test_obstacles_enter_only_when_real(extractor):
    env = gym.make("CrowdCircle-v0")
    obs = _obs(env)
    torch.manual_seed(0)
    ex = extractor(_space(5, obstacles=2))
    seg = torch.tensor([[[-1.0, -2.0, 1.0, -2.0], [5.0, 5.0, 6.0, 5.0]]])
    with torch.no_grad():
        none = ex({**_batch(obs), "obstacles": torch.zeros(1, 2, 4), "obstacle_mask": torch.zeros(1, 2)})
        masked = ex({**_batch(obs), "obstacles": seg * 1e3, "obstacle_mask": torch.zeros(1, 2)})
        real = ex({**_batch(obs), "obstacles": seg, "obstacle_mask": torch.tensor([[1.0, 0.0]])})
    assert torch.equal(masked, none)
    assert not torch.allclose(real, none)


def test_obstacle_features_of_a_segment_across_the_goal_direction():
    """Robot at the origin heading to (0, 4): the frame's x axis is world +y, its y axis world -x.
    The segment (-1, 2)-(1, 2) has end points (2, 1), (2, -1), closest point (2, 0), and lies
    2 - 0.3 = 1.7 m from the robot's disc."""
    robot = torch.tensor([[0.0, 0.0, 0.0, 0.0, 0.3, 0.0, 4.0, 1.0, np.pi / 2]])
    feats = obstacle_features(robot, torch.tensor([[[-1.0, 2.0, 1.0, 2.0], [3.0, 1.0, 3.0, 1.0]]]))
    torch.testing.assert_close(feats[0, 0], torch.tensor([2.0, 1.0, 2.0, -1.0, 2.0, 0.0, 1.7]), atol=1e-6, rtol=0)
    # a zero-length segment is the point (3, 1): frame (1, -3), distance sqrt(10) - 0.3
    torch.testing.assert_close(feats[0, 1], torch.tensor([1.0, -3.0, 1.0, -3.0, 1.0, -3.0, 10**0.5 - 0.3]),
                               atol=1e-6, rtol=0)


@pytest.mark.parametrize(
    ("space", "kwargs", "message"),
    [
        (spaces.Box(0, 1, (3,)), {}, "must be a gymnasium Dict"),
        (spaces.Dict({"robot": spaces.Box(0, 1, (9,)), "humans": spaces.Box(0, 1, (2, 5))}), {}, "keys must be"),
        (_space(3).spaces | {"obstacles": spaces.Box(0, 1, (2, 4))}, {}, "keys must be"),
        (spaces.Dict({**_space(3).spaces, "humans": spaces.Box(0, 1, (3, 4))}), {}, "shapes must be"),
        (_space(3), {"features_dim": 0}, "features_dim"),
        (_space(3), {"kinematics": "diff"}, "kinematics"),
    ],
)
def test_bad_space_or_setting_is_refused_by_name(space, kwargs, message):
    space = spaces.Dict(space) if isinstance(space, dict) else space
    with pytest.raises((TypeError, ValueError), match=message):
        RelationalGraphExtractor(space, **kwargs)
