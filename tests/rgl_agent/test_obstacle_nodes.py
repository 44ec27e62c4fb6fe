"""Obstacle nodes in the value graphs of RGL-Linear and MP-RGL (``obstacle_nodes``): the robot-centric
edge features, the masking of padding and of edges beyond the sensing range (exact: far obstacles
give the values of none), order invariance, the policies' option, files and explanations."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import crowdnav_env  # noqa: F401  (registers the ids)
import rgl_agent
from crowdnav_env.obstacle_geometry import point_segment_distance, segment_offsets
from rgl_agent.features import OBSTACLE_DIM, obstacle_features
from rgl_agent.nets import DEFAULT_OBSTACLE_RANGE, MPRGLValueNetwork, RGLLinearValueNetwork, obstacle_nodes_of
from rgl_agent.policies import load_policy, make_policy

NETS = [MPRGLValueNetwork, RGLLinearValueNetwork]
M, K, N, E = 3, 4, 5, 6


def _states(seed: int = 0):
    """M nodes of K robot states near the origin, N humans (some padded), E edges within 2 m."""
    g = torch.Generator().manual_seed(seed)
    robot = torch.randn(M, K, 9, generator=g)
    robot[..., 4], robot[..., 7] = 0.3, 1.0
    humans = torch.randn(M, N, 5, generator=g)
    mask = torch.ones(M, N)
    mask[0, 3:] = 0.0
    edges = torch.rand(M, E, 4, generator=g) * 2.0 - 1.0
    edge_mask = torch.ones(M, E)
    return robot, humans, mask, edges, edge_mask


def _net(cls, **kw):
    torch.manual_seed(1)
    return cls(obstacle_nodes=True, **kw).eval()


@pytest.mark.parametrize("cls", NETS)
def test_far_or_padded_obstacles_give_exactly_the_values_of_none(cls):
    net = _net(cls)
    robot, humans, mask, edges, edge_mask = _states()
    with torch.no_grad():
        none = net(robot, humans, mask)
        far = net(robot, humans, mask, edges + 50.0, edge_mask)  # beyond the 3 m range of every state
        padded = net(robot, humans, mask, edges, torch.zeros(M, E))
        near = net(robot, humans, mask, edges, edge_mask)
    assert torch.equal(far, none) and torch.equal(padded, none)
    assert (near - none).abs().max() > 1e-4  # the edges in range do change the values


@pytest.mark.parametrize("cls", NETS)
def test_zero_edge_slots_give_exactly_the_values_of_none(cls):
    """obstacles (M, 0, 4), obstacle_mask (M, 0) (a batch whose edge slots are all dropped as padding, as
    the planner does): no obstacle nodes, the values of no obstacles bit for bit."""
    net = _net(cls)
    robot, humans, mask, _, _ = _states()
    feats, real = obstacle_nodes_of(robot, torch.zeros(M, 0, 4), torch.zeros(M, 0), DEFAULT_OBSTACLE_RANGE)
    assert feats.shape == (M, K, 0, OBSTACLE_DIM) and real.shape == (M, K, 0)
    with torch.no_grad():
        assert torch.equal(net(robot, humans, mask, torch.zeros(M, 0, 4), torch.zeros(M, 0)), net(robot, humans, mask))


@pytest.mark.parametrize("cls", NETS)
def test_obstacle_order_and_extra_padding_rows_change_values_only_by_rounding(cls):
    net = _net(cls)
    robot, humans, mask, edges, edge_mask = _states(2)
    perm = torch.randperm(E, generator=torch.Generator().manual_seed(0))
    extra = torch.cat([edges, torch.full((M, 3, 4), 0.25)], dim=1)  # garbage in padding rows
    extra_mask = torch.cat([edge_mask, torch.zeros(M, 3)], dim=1)
    with torch.no_grad():
        v = net(robot, humans, mask, edges, edge_mask)
        torch.testing.assert_close(net(robot, humans, mask, edges[:, perm], edge_mask[:, perm]), v, rtol=0, atol=1e-6)
        torch.testing.assert_close(net(robot, humans, mask, extra, extra_mask), v, rtol=0, atol=1e-6)


@pytest.mark.parametrize("cls", NETS)
def test_an_edge_counts_within_the_sensing_range_and_not_beyond_it(cls):
    net = _net(cls, obstacle_range=2.0)
    robot, humans, mask, _, _ = _states(3)
    robot[..., 0:2] = 0.0
    mask_one = torch.ones(M, 1)
    with torch.no_grad():
        none = net(robot, humans, mask)
        inside = net(robot, humans, mask, torch.tensor([[[1.9, -1.0, 1.9, 1.0]]]).expand(M, 1, 4), mask_one)
        beyond = net(robot, humans, mask, torch.tensor([[[2.1, -1.0, 2.1, 1.0]]]).expand(M, 1, 4), mask_one)
    assert torch.equal(beyond, none) and not torch.equal(inside, none)


def test_obstacle_features_are_the_edge_in_the_robot_centric_frame():
    # robot at (1, 1) heading to its goal at (1, 5): the frame's x axis is world +y
    robot = torch.tensor([[1.0, 1.0, 0.0, 0.0, 0.3, 1.0, 5.0, 1.0, 0.0]])
    edge = torch.tensor([[[3.0, 0.0, 3.0, 4.0]]])  # a wall x = 3 from y = 0 to 4
    f = obstacle_features(robot, edge)[0, 0]
    assert f.shape == (OBSTACLE_DIM,)
    # endpoints (3, 0) and (3, 4) relative to the robot: (2, -1) and (2, 3) -> frame (x', y') = (dy, -dx)
    torch.testing.assert_close(f, torch.tensor([-1.0, -2.0, 3.0, -2.0, 0.0, -2.0, 2.0, 1.7]))


def test_segment_offsets_on_tensors_equal_the_numpy_geometry():
    rng = np.random.default_rng(0)
    points, edges = rng.normal(size=(7, 2)), rng.normal(size=(5, 4))
    edges[0, 2:] = edges[0, :2]  # a zero-length edge
    d = segment_offsets(torch.from_numpy(points)[:, None], torch.from_numpy(edges)[None]).norm(dim=-1)
    np.testing.assert_allclose(d.numpy(), point_segment_distance(points, edges), rtol=0, atol=1e-12)


@pytest.mark.parametrize("cls", NETS)
def test_networks_without_obstacle_nodes_keep_the_paper_parameters_and_ignore_edges(cls):
    plain = cls()
    assert plain.obstacle_nodes is False and not any(".f_o." in k for k in plain.state_dict())
    with_nodes = _net(cls)
    assert {k for k in with_nodes.state_dict() if ".f_o." in k} and with_nodes.obstacle_range == DEFAULT_OBSTACLE_RANGE
    robot, humans, mask, edges, edge_mask = _states()
    with torch.no_grad():
        assert torch.equal(plain(robot, humans, mask, edges, edge_mask), plain(robot, humans, mask))


def test_bad_obstacle_options_are_refused_naming_the_value():
    with pytest.raises(ValueError, match=r"obstacle_range must be a finite number > 0 \(m\), got -1.0"):
        MPRGLValueNetwork(obstacle_nodes=True, obstacle_range=-1.0)
    with pytest.raises(ValueError, match="obstacle_nodes must be True or False, got 'yes'"):
        RGLLinearValueNetwork(obstacle_nodes="yes")
    env = gym.make("CrowdObstacles-v0")
    with pytest.raises(ValueError, match="lm-sarl-linear has no obstacle nodes"):
        make_policy("lm-sarl-linear", env.observation_space, env.action_space, obstacle_nodes=True)


@pytest.fixture(scope="module")
def obstacle_observations():
    """The CrowdObstacles-v0 env and observations of two seeded episodes under seeded random actions."""
    env = gym.make("CrowdObstacles-v0")
    rng = np.random.default_rng(0)
    out = []
    for seed in (0, 1):
        obs, _ = env.reset(seed=seed)
        for _ in range(12):
            out.append(obs)
            obs, _, terminated, truncated, _ = env.step(int(rng.integers(81)))
            if terminated or truncated:
                break
    env.close()
    return env, out


@pytest.mark.parametrize("name", ["rgl-linear", "mp-rgl-multistep", "mp-rgl-rc"])
def test_obstacle_node_policy_file_round_trip_gives_the_same_actions(name, obstacle_observations, tmp_path):
    env, observations = obstacle_observations
    policy = make_policy(name, env.observation_space, env.action_space, seed=4, obstacle_nodes=True,
                         obstacle_range=2.5)
    policy.save(tmp_path / "p.safetensors")
    loaded = load_policy(tmp_path / "p.safetensors")  # spaces from the file: obstacle keys included
    assert loaded.settings()["obstacle_nodes"] is True and loaded.settings()["obstacle_range"] == 2.5
    assert "obstacles" in loaded.observation_space.spaces
    for obs in observations:
        assert loaded.predict(obs, deterministic=True)[0] == policy.predict(obs, deterministic=True)[0]
    batch = {k: np.stack([o[k] for o in observations]) for k in observations[0]}
    np.testing.assert_array_equal(loaded.predict(batch)[0], policy.predict(batch)[0])


def test_policy_files_record_whether_the_value_graph_has_obstacle_nodes(tmp_path):
    env = gym.make("CrowdCircle-v0")
    policy = make_policy("mp-rgl-onestep", env.observation_space, env.action_space, seed=0)
    assert policy.settings()["obstacle_nodes"] is False
    settings = policy.settings()
    for key in ("obstacle_nodes", "obstacle_range"):  # files saved before the option load as without nodes
        del settings[key]
    old = type(policy)(env.observation_space, env.action_space, **settings)
    assert old.obstacle_nodes is False


def test_shipped_policy_without_obstacle_weights_acts_in_an_obstacle_world(obstacle_observations):
    env, observations = obstacle_observations
    plain = rgl_agent.load_pretrained("mp-rgl-multistep", seed=0)
    policy = rgl_agent.load_pretrained("mp-rgl-multistep", seed=0, observation_space=env.observation_space)
    obs = observations[0]
    robot, humans, mask = policy.observation_tensors(obs)
    edges, edge_mask = policy.obstacle_tensors(obs)
    with torch.no_grad():  # the graph ignores the edges, as before obstacle nodes existed
        v = policy.value_net(robot[:, None], humans, mask, edges, edge_mask)
        assert torch.equal(v, plain.value_net(robot[:, None], humans, mask))
    for o in observations:
        assert 0 <= int(policy.predict(o, deterministic=True)[0]) < 81


def test_explain_with_obstacle_nodes_shows_the_obstacle_rows(obstacle_observations):
    env, observations = obstacle_observations
    policy = make_policy("mp-rgl-multistep", env.observation_space, env.action_space, seed=4, obstacle_nodes=True)
    out = policy.explain(observations[3])
    n, o = env.observation_space["humans"].shape[0], env.observation_space["obstacles"].shape[0]
    assert out["relation"].shape == (1, n + 1 + o, n + 1 + o)
    np.testing.assert_allclose(out["relation"].sum(-1), 1.0, rtol=0, atol=1e-5)
    real = observations[3]["obstacle_mask"] > 0.5
    assert np.all(out["relation"][0, :, n + 1:][:, ~real] == 0.0)  # padding rows get no attention
