"""SB3 features extractors over the crowd-navigation Dict observation.

Both extractors read the world-frame observation of ``crowdnav_env`` (robot (9,), humans (N, 5),
mask (N,), and, in worlds with static obstacles, obstacles (M, 4) as segments x1, y1, x2, y2 in m
with obstacle_mask (M,)), move it into the robot-centric frame (origin at the robot, x axis towards
its goal, :func:`rgl_agent.features.robot_frame_features`), embed every entity with an MLP of its
kind, and pool over the real entities only:

- :class:`RelationalGraphExtractor`: the relational graph of MP-RGL (embedded-Gaussian relation
  matrix, masked row softmax, message passing with residuals); the robot node's features out.
- :class:`AttentionExtractor`: SARL's attention pooling of the entities against their mean, the
  pooled feature next to the robot's own features.

Padded slots are zeroed before any embedding and get exactly zero weight in every softmax, so their
values cannot change the output; any slot count works, and so does a crowd with no real human.
Use them as ``PPO("MultiInputPolicy", env, policy_kwargs=dict(features_extractor_class=...))``.
"""

from __future__ import annotations

import math

import torch
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from ..features import HUMAN_DIM, SELF_DIM, robot_frame_features
from ..nets import masked_softmax, mlp

__all__ = ["KINEMATICS", "OBSTACLE_DIM", "AttentionExtractor", "RelationalGraphExtractor", "obstacle_features"]

#: Robot-centric features of one obstacle segment: both end points, the segment's closest point to
#: the robot (m, robot frame), and the boundary distance from the robot's disc to it (m).
OBSTACLE_DIM = 7
KINEMATICS = ("holonomic", "unicycle")


def _check_space(observation_space: spaces.Space) -> tuple[int, int]:
    """(human slots N, obstacle slots M, 0 without obstacles) of a valid crowdnav Dict space, else raise."""
    if not isinstance(observation_space, spaces.Dict):
        raise TypeError(f"observation_space must be a gymnasium Dict, got {observation_space!r}")
    keys = set(observation_space.spaces)
    base, extra = {"robot", "humans", "mask"}, {"obstacles", "obstacle_mask"}
    if not base <= keys or not keys <= base | extra or len(keys & extra) == 1:
        raise ValueError(
            "observation_space keys must be robot, humans, mask, optionally with both obstacles and obstacle_mask; "
            f"got {sorted(keys)}"
        )
    shapes = {k: observation_space[k].shape for k in keys}
    n = shapes["humans"][0] if len(shapes["humans"]) == 2 else -1
    if shapes["robot"] != (9,) or shapes["humans"] != (n, 5) or shapes["mask"] != (n,):
        raise ValueError(f"observation shapes must be robot (9,), humans (N, 5), mask (N,), got {shapes}")
    m = 0
    if "obstacles" in keys:
        m = shapes["obstacles"][0] if len(shapes["obstacles"]) == 2 else -1
        if shapes["obstacles"] != (m, 4) or shapes["obstacle_mask"] != (m,):
            raise ValueError(f"obstacle shapes must be obstacles (M, 4), obstacle_mask (M,), got {shapes}")
    return n, m


def obstacle_features(robot: torch.Tensor, segments: torch.Tensor) -> torch.Tensor:
    """Robot-centric features of obstacle segments: (B, 9), (B, M, 4) -> (B, M, 7).

    x1', y1', x2', y2' (end points), cx', cy' (the segment's closest point to the robot) in the
    frame whose origin is the robot and whose x axis points at the goal, and the boundary distance
    |c| - robot radius (m; negative when touching). A zero-length segment is a point."""
    px, py, r = robot[:, 0:1], robot[:, 1:2], robot[:, 4:5]
    rot = torch.atan2(robot[:, 6:7] - py, robot[:, 5:6] - px)
    c, s = torch.cos(rot), torch.sin(rot)
    ax, ay = segments[..., 0] - px, segments[..., 1] - py
    bx, by = segments[..., 2] - px, segments[..., 3] - py
    ex, ey = bx - ax, by - ay
    length2 = ex * ex + ey * ey
    t = ((-ax * ex - ay * ey) / length2.clamp(min=1e-12)).clamp(0.0, 1.0)
    cx, cy = ax + t * ex, ay + t * ey

    def rotate(x: torch.Tensor, y: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return x * c + y * s, y * c - x * s

    (ax, ay), (bx, by), (qx, qy) = rotate(ax, ay), rotate(bx, by), rotate(cx, cy)
    dist = torch.sqrt(cx * cx + cy * cy) - r
    return torch.stack([ax, ay, bx, by, qx, qy, dist], dim=-1)


class _CrowdExtractor(BaseFeaturesExtractor):
    """Shared part: validation, the robot-centric transform with padded slots zeroed."""

    def __init__(self, observation_space: spaces.Dict, features_dim: int, kinematics: str) -> None:
        self.human_slots, self.obstacle_slots = _check_space(observation_space)
        if isinstance(features_dim, bool) or not isinstance(features_dim, int) or features_dim < 1:
            raise ValueError(f"features_dim must be an integer >= 1, got {features_dim!r}")
        if kinematics not in KINEMATICS:
            raise ValueError(f"kinematics must be one of {list(KINEMATICS)}, got {kinematics!r}")
        super().__init__(observation_space, features_dim)
        self.kinematics = kinematics
        self.has_obstacles = self.obstacle_slots > 0

    def entities(self, obs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """robot self features (B, 6); human features (B, N, 7) and mask (B, N) bool; with obstacles,
        obstacle features (B, M, 7) and mask (B, M). Padded rows are all zero."""
        robot = obs["robot"].float()
        humans = obs["humans"].float()
        real_h = obs["mask"] > 0.5
        # zero the padding first: its values must not reach any arithmetic (inf * 0 would be NaN)
        humans = torch.where(real_h[..., None], humans, torch.zeros((), dtype=humans.dtype))
        self_f, human_f = robot_frame_features(robot, humans, self.kinematics == "unicycle")
        out = {"self": self_f, "humans": torch.where(real_h[..., None], human_f, 0.0), "human_mask": real_h}
        if self.has_obstacles:
            real_o = obs["obstacle_mask"] > 0.5
            seg = torch.where(real_o[..., None], obs["obstacles"].float(), 0.0)
            out["obstacles"] = torch.where(real_o[..., None], obstacle_features(robot, seg), 0.0)
            out["obstacle_mask"] = real_o
        return out


class RelationalGraphExtractor(_CrowdExtractor):
    """MP-RGL's relational graph as an SB3 features extractor; output: the robot node, (B, features_dim).

    Nodes X = [f_r(robot self features); f_h(humans); f_o(obstacles)] (x_dim = features_dim
    each; f_* are MLPs in -> hidden -> x_dim with ReLU), relation matrix A = softmax(X W_a X^T)
    over real nodes only, then ``num_layers`` layers H(l+1) = relu(A H(l) W(l)) + H(l), H(0) = X.
    Only the robot row of the last layer is computed (nothing else reaches it).

    observation_space: the env's Dict space (see the module docstring). kinematics: "unicycle"
    adds the robot's heading relative to the goal direction to its features (0 otherwise).
    """

    def __init__(
        self,
        observation_space: spaces.Dict,
        features_dim: int = 64,
        hidden: int = 64,
        num_layers: int = 2,
        kinematics: str = "holonomic",
    ) -> None:
        super().__init__(observation_space, features_dim, kinematics)
        if isinstance(hidden, bool) or not isinstance(hidden, int) or hidden < 1:
            raise ValueError(f"hidden must be an integer >= 1, got {hidden!r}")
        if isinstance(num_layers, bool) or not isinstance(num_layers, int) or num_layers < 1:
            raise ValueError(f"num_layers must be an integer >= 1, got {num_layers!r}")
        x = features_dim
        self.f_r = mlp(SELF_DIM, [hidden, x], last_relu=True)
        self.f_h = mlp(HUMAN_DIM, [hidden, x], last_relu=True)
        self.f_o = mlp(OBSTACLE_DIM, [hidden, x], last_relu=True) if self.has_obstacles else None
        std = math.sqrt(2.0 / (2 * x))  # Xavier normal for the square x_dim x x_dim matrices
        self.w_a = nn.Parameter(torch.randn(x, x) * std)
        self.w = nn.ParameterList([nn.Parameter(torch.randn(x, x) * std) for _ in range(num_layers)])

    def graph(self, obs: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """The robot row of the last layer (B, x_dim) and the relation matrix A (B, K, K), K = 1 + N (+ M)."""
        e = self.entities(obs)
        parts = [self.f_r(e["self"])[:, None, :], self.f_h(e["humans"])]
        human_mask = e["human_mask"]
        real = [human_mask.new_ones((human_mask.shape[0], 1)), human_mask]  # the robot node (shaped for N = 0 too)
        if self.f_o is not None:
            parts.append(self.f_o(e["obstacles"]))
            real.append(e["obstacle_mask"])
        x = torch.cat(parts, dim=1)  # (B, K, D)
        node_real = torch.cat(real, dim=1)[:, None, :]  # (B, 1, K)
        a = masked_softmax((x @ self.w_a) @ x.transpose(1, 2), node_real)
        h = x
        last = len(self.w) - 1
        for i, w in enumerate(self.w):
            if i == last:
                h = torch.relu((a[:, :1, :] @ h) @ w) + h[:, :1, :]
            else:
                h = torch.relu(a @ (h @ w)) + h
        return h[:, 0, :], a

    def forward(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        return self.graph(observations)[0]


class AttentionExtractor(_CrowdExtractor):
    """SARL-style attention pooling as an SB3 features extractor: (B, features_dim).

    Each entity's joint features [robot self (6), entity (7)] go through mlp1 (-> hidden -> hidden,
    ReLU) and mlp2 (-> pooled_dim); scores from an MLP on [mlp1 output, masked mean of mlp1 over real
    entities]; a masked softmax weights mlp2's outputs; out = [robot self features, pooled],
    pooled_dim = features_dim - 6. Obstacles (when present) have their own mlp1 and join the pool.
    """

    def __init__(
        self, observation_space: spaces.Dict, features_dim: int = 56, hidden: int = 100, kinematics: str = "holonomic"
    ) -> None:
        super().__init__(observation_space, features_dim, kinematics)
        if features_dim <= SELF_DIM:
            raise ValueError(f"features_dim must exceed the {SELF_DIM} robot self features, got {features_dim}")
        if isinstance(hidden, bool) or not isinstance(hidden, int) or hidden < 1:
            raise ValueError(f"hidden must be an integer >= 1, got {hidden!r}")
        self.mlp1_h = mlp(SELF_DIM + HUMAN_DIM, [hidden, hidden], last_relu=True)
        self.mlp1_o = mlp(SELF_DIM + OBSTACLE_DIM, [hidden, hidden], last_relu=True) if self.has_obstacles else None
        self.mlp2 = mlp(hidden, [hidden, features_dim - SELF_DIM])
        self.attention = mlp(2 * hidden, [hidden, 1])

    def pool(self, obs: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """Features (B, features_dim) and attention weights (B, N (+ M)), 0 for padded slots."""
        e = self.entities(obs)
        self_f = e["self"]

        def joint(f: torch.Tensor) -> torch.Tensor:
            return torch.cat([self_f[:, None, :].expand(-1, f.shape[1], -1), f], dim=-1)

        parts, real = [self.mlp1_h(joint(e["humans"]))], [e["human_mask"]]
        if self.mlp1_o is not None:
            parts.append(self.mlp1_o(joint(e["obstacles"])))
            real.append(e["obstacle_mask"])
        e1 = torch.cat(parts, dim=1)  # (B, K, hidden)
        real_k = torch.cat(real, dim=1)  # (B, K)
        realf = real_k[..., None].to(e1.dtype)
        mean = (e1 * realf).sum(dim=1, keepdim=True) / realf.sum(dim=1, keepdim=True).clamp(min=1.0)
        scores = self.attention(torch.cat([e1, mean.expand_as(e1)], dim=-1))[..., 0]
        weights = masked_softmax(scores, real_k)
        pooled = (weights[..., None] * self.mlp2(e1)).sum(dim=1)
        return torch.cat([self_f, pooled], dim=-1), weights

    def forward(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        return self.pool(observations)[0]
