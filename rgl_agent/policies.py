"""SB3 policies for crowd navigation: ORCA, LM-SARL-Linear, RGL-Linear, MP-RGL.

Every policy is a :class:`stable_baselines3.common.policies.BasePolicy`, so
``predict(observation, state=None, episode_start=None, deterministic=False)`` takes one
``CrowdCircle-v0`` observation or a VecEnv batch, and SB3's ``evaluate_policy`` runs it. A policy
reads only the observation (world-frame Dict: robot (9,), humans (N, 5), mask (N,)) and the env
settings passed at construction as a :class:`crowdnav_env.CrowdNavConfig` (time step,
kinematics, v_pref, reward terms, discount; default: the benchmark). Discrete actions are indices
into the 81-action table of :mod:`crowdnav_env.kinematics`; with a Box action space the policy
returns the env's normalised continuous command (holonomic: world velocity / v_pref).

Visualisation data come from explicit calls (:meth:`PlanningPolicy.explain`), never from
attributes an env would read. Each policy owns its ``np_random`` / ``torch_generator``.
``save(path)`` / ``load(path)`` use one safetensors file (weights + JSON metadata), written
atomically and validated on load.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pyrvo
import torch
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy

from crowdnav_env import CrowdNavConfig
from crowdnav_env.atomic import atomic_write
from crowdnav_env.humans import preferred_velocity
from crowdnav_env.kinematics import N_ACTIONS, UNICYCLE_MAX_TURN, action_table, action_to_normalized
from crowdnav_env.observation import observation_space as make_observation_space
from crowdnav_env.reward import RewardFunction
from crowdnav_env.state import HUMAN_STATE_FIELDS, ROBOT_STATE_FIELDS

from .models import LearnedModel, LinearModel, TransitionModel
from .nets import (
    DEFAULT_OBSTACLE_RANGE,
    MotionNetwork,
    MPRGLValueNetwork,
    RGLLinearValueNetwork,
    RobotCentricMotionNetwork,
    SARLValueNetwork,
    check_obstacle_options,
)
from .planner import Planner, PlanResult

__all__ = [
    "CrowdNavPolicy",
    "ORCAPolicy",
    "PlanningPolicy",
    "LMSARLLinearPolicy",
    "RGLLinearPolicy",
    "MPRGLPolicy",
    "MPRGLOnestepPolicy",
    "MPRGLMultistepPolicy",
    "MPRGLRobotCentricPolicy",
    "VALUE_FRAMES",
    "MOTION_FRAMES",
    "POLICY_NAMES",
    "POLICY_CLASSES",
    "make_policy",
    "load_policy",
    "PolicyFileError",
    "FORMAT_NAME",
    "FORMAT_VERSION",
]

FORMAT_NAME = "rgl_agent.policy"
FORMAT_VERSION = 2  # 2: the metadata carries a sha256 of the weights; 1 (no checksum) still loads
_META_KEY = "rgl_agent"
OBSERVATION_LAYOUT = {"robot": list(ROBOT_STATE_FIELDS), "humans": list(HUMAN_STATE_FIELDS), "frame": "world"}


class PolicyFileError(ValueError):
    """A policy file cannot be loaded; the message names the file and what is wrong."""


def _package_version() -> str:
    from . import __version__

    return __version__


def _as_tensor(x: Any) -> torch.Tensor:
    return x.float() if isinstance(x, torch.Tensor) else torch.as_tensor(np.asarray(x, dtype=np.float32))


class CrowdNavPolicy(BasePolicy):
    """Base of the crowd-navigation policies.

    observation_space: the env's Dict space (robot (9,), humans (N, 5), mask (N,)).
    action_space: ``Discrete(81)`` (indices into the action table) or ``Box(2,)``.
    config: the env's settings (default :class:`CrowdNavConfig()`, the benchmark).
    seed: seeds the policy's own ``np_random`` and ``torch_generator`` and its weight init.
    """

    method: ClassVar[str] = ""

    def __init__(
        self,
        observation_space: spaces.Dict,
        action_space: spaces.Space,
        config: CrowdNavConfig | None = None,
        seed: int | None = None,
    ) -> None:
        super().__init__(observation_space, action_space)
        self.config = CrowdNavConfig() if config is None else config
        if not isinstance(self.config, CrowdNavConfig):
            raise TypeError(f"config must be a crowdnav_env.CrowdNavConfig, got {type(self.config).__name__}")
        _check_observation_space(observation_space)
        if isinstance(action_space, spaces.Discrete):
            if int(action_space.n) != N_ACTIONS:
                raise ValueError(f"a Discrete action space must have {N_ACTIONS} actions, got {action_space.n}")
        elif not (isinstance(action_space, spaces.Box) and action_space.shape == (2,)):
            raise ValueError(f"action_space must be Discrete({N_ACTIONS}) or Box(2,), got {action_space}")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0):
            raise ValueError(f"seed must be an integer >= 0 or None, got {seed!r}")
        self.seed = None if seed is None else int(seed)  # a NumPy integer would not go into the JSON metadata
        self.np_random = np.random.default_rng(seed)
        self.torch_generator = torch.Generator().manual_seed(int(self.np_random.integers(2**62)))
        self.action_table = action_table(self.config.kinematics, self.config.robot_v_pref)  # (81, 2)
        self._table_t = torch.as_tensor(self.action_table, dtype=torch.float32)
        # the same actions as the continuous env's normalised commands
        self._command_table_t = torch.as_tensor(
            action_to_normalized(self.config.kinematics, self.action_table, self.config.robot_v_pref),
            dtype=torch.float32,
        )

    @property
    def discrete(self) -> bool:
        return isinstance(self.action_space, spaces.Discrete)

    # ------------------------------------------------------------------ helpers
    @staticmethod
    def observation_tensors(observation: dict[str, Any]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """One observation or a batch (NumPy or torch) -> robot (B, 9), humans (B, N, 5), mask (B, N)."""
        if not isinstance(observation, dict):
            raise TypeError(
                f"observation must be a dict with keys robot, humans, mask, got {type(observation).__name__}"
                + (" (did you pass the (obs, info) tuple of env.reset()?)" if isinstance(observation, tuple) else "")
            )
        robot, humans, mask = (_as_tensor(observation[k]) for k in ("robot", "humans", "mask"))
        if robot.ndim == 1:
            robot, humans, mask = robot[None], humans[None], mask[None]
        return robot, humans, mask

    @staticmethod
    def obstacle_tensors(observation: dict[str, Any]) -> tuple[torch.Tensor, torch.Tensor] | None:
        """The static obstacle edges of one observation or a batch: (obstacles (B, O, 4), obstacle_mask
        (B, O)), or None where the observation has none (a world without obstacles)."""
        if "obstacles" not in observation:
            return None
        edges, mask = _as_tensor(observation["obstacles"]), _as_tensor(observation["obstacle_mask"])
        return (edges[None], mask[None]) if edges.ndim == 2 else (edges, mask)

    def settings(self) -> dict[str, Any]:
        """Constructor keywords (besides spaces and config) that rebuild this policy."""
        return {"seed": self.seed}

    def predict(
        self,
        observation: dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """SB3's ``predict`` contract (one observation -> one action, a batch -> a batch), without
        SB3's generic deep copy of the observation dict (a third of a decision's time here).
        Anything other than a Dict observation goes to SB3's own ``predict`` and its errors."""
        if not isinstance(observation, dict):
            return super().predict(observation, state, episode_start, deterministic)
        space = self.observation_space
        missing = [k for k in space.spaces if k not in observation]
        if missing:
            raise ValueError(f"observation lacks the keys {missing} of this policy's observation space "
                             f"{sorted(space.spaces)}")
        # every key of the space: the crowd, and the obstacle edges in worlds that have them
        arrays = {k: np.asarray(observation[k], dtype=np.float32) for k in space.spaces}
        vectorized = arrays["robot"].ndim == 2
        for k, a in arrays.items():
            shape = space[k].shape
            if a.shape[vectorized:] != shape or (vectorized and a.shape[0] != arrays["robot"].shape[0]):
                raise ValueError(f"observation[{k!r}] has shape {a.shape}; expected {shape} or (n_envs, *{shape})")
        if self.training:
            self.set_training_mode(False)
        fast = None if vectorized else self._predict_one(arrays["robot"], arrays["humans"], arrays["mask"],
                                                         arrays.get("obstacles"), arrays.get("obstacle_mask"))
        if fast is not None:
            if isinstance(self.action_space, spaces.Box):
                fast = np.clip(fast, self.action_space.low, self.action_space.high)
            return fast, state
        with torch.no_grad():
            actions = self._predict({k: torch.from_numpy(a) for k, a in arrays.items()}, deterministic)
        actions = actions.cpu().numpy().reshape((-1, *self.action_space.shape))
        if isinstance(self.action_space, spaces.Box):
            actions = np.clip(actions, self.action_space.low, self.action_space.high)
        if not vectorized:
            actions = actions.squeeze(axis=0)
        return actions, state

    def _predict_one(self, robot: np.ndarray, humans: np.ndarray, mask: np.ndarray, obstacles: np.ndarray | None = None,
                     obstacle_mask: np.ndarray | None = None) -> np.ndarray | None:
        """The env action for one observation (float32 arrays robot (9,), humans (N, 5), mask
        (N,), and obstacles (O, 4), obstacle_mask (O,) in worlds with obstacles) computed without
        torch tensors, or None (the default) to go through :meth:`_predict`. Must equal what
        :meth:`_predict` returns for the batch of one."""
        return None

    def _to_env_actions(self, index: torch.Tensor) -> torch.Tensor:
        """Action indices (B,) -> what the action space expects: (B,) indices or (B, 2) actions."""
        return index if self.discrete else self._command_table_t[index]

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | os.PathLike) -> None:
        """Write weights and metadata to one safetensors file, atomically (temp file + rename)."""
        from safetensors.torch import save as save_bytes

        path = Path(path)
        meta = {
            "format": FORMAT_NAME,
            "format_version": FORMAT_VERSION,
            "method": self.method,
            "package_version": _package_version(),
            "config": self.config.to_dict(),
            "settings": self.settings(),
            "observation_layout": {
                **OBSERVATION_LAYOUT,
                "slots": int(self.observation_space["humans"].shape[0]),
                # worlds with obstacles only: the rows of the obstacles key (a loaded policy reads them)
                **({"obstacle_slots": int(self.observation_space["obstacles"].shape[0])}
                   if "obstacles" in self.observation_space.spaces else {}),
            },
            "action_space": _action_space_to_json(self.action_space),
        }
        tensors = {k: v.detach().cpu().contiguous() for k, v in self.state_dict().items()}
        meta["sha256"] = _tensors_digest(tensors)
        atomic_write(path, save_bytes(tensors, metadata={_META_KEY: json.dumps(meta)}))

    @classmethod
    def load(  # type: ignore[override]
        cls,
        path: str | os.PathLike,
        device: str | torch.device = "cpu",
        observation_space: spaces.Dict | None = None,
        action_space: spaces.Space | None = None,
    ) -> "CrowdNavPolicy":
        """Load a policy saved by :meth:`save`. On a subclass, the file's method must match it.

        The spaces default to those recorded in the file. Raises :class:`PolicyFileError`
        (naming the file) on a missing, corrupt, truncated or mismatched file."""
        return load_policy(path, device=device, observation_space=observation_space, action_space=action_space,
                           expect_class=None if cls is CrowdNavPolicy else cls)


def _check_observation_space(space: spaces.Space) -> None:
    want = {"robot": (len(ROBOT_STATE_FIELDS),), "humans": (None, len(HUMAN_STATE_FIELDS)), "mask": (None,)}
    # Worlds with static obstacles add these keys; the paper's methods read the crowd only.
    optional = {"obstacles", "obstacle_mask"}
    if not isinstance(space, spaces.Dict) or not set(want) <= set(space.spaces) <= set(want) | optional:
        raise ValueError(f"observation_space must be a Dict with keys robot, humans, mask (and optionally obstacles, "
                         f"obstacle_mask: the crowdnav_env layout), got {space}")
    shapes = {k: space[k].shape for k in want}
    slots = shapes["humans"][0] if len(shapes["humans"]) == 2 else None
    ok = (shapes["robot"] == want["robot"] and shapes["humans"] == (slots, want["humans"][1])
          and shapes["mask"] == (slots,))
    if not ok:
        raise ValueError(f"observation_space shapes must be robot (9,), humans (N, 5), mask (N,), got {shapes}")


def _action_space_to_json(space: spaces.Space) -> dict[str, Any]:
    if isinstance(space, spaces.Discrete):
        return {"type": "discrete", "n": int(space.n)}
    return {"type": "box", "low": space.low.tolist(), "high": space.high.tolist()}


def _action_space_from_json(d: dict[str, Any]) -> spaces.Space:
    if d["type"] == "discrete":
        return spaces.Discrete(int(d["n"]))
    return spaces.Box(np.array(d["low"], np.float32), np.array(d["high"], np.float32))


# ---------------------------------------------------------------------- ORCA
def obstacle_vertex_lists(edges: np.ndarray, edge_mask: np.ndarray) -> list[list[tuple[float, float]]]:
    """The RVO2 obstacles of an observation's edges (M, 4) (x1, y1, x2, y2, m) and mask (M,).

    The env lists a polygon's edges in order, each starting where the previous one ends and the
    last closing on the first (counter-clockwise, as RVO2 wants its polygons); such a closed run
    of at least 3 edges becomes one polygon (its vertices). Every other real edge (a wall, or part
    of an open chain) becomes a two-vertex obstacle. Padding rows (mask 0) are skipped."""
    edges = np.asarray(edges, dtype=np.float64)
    edge_mask = np.asarray(edge_mask)
    if edges.ndim != 2 or edges.shape[1] != 4 or edge_mask.shape != edges.shape[:1]:
        raise ValueError(f"obstacles must be (M, 4) with obstacle_mask (M,), got {edges.shape} and {edge_mask.shape}")
    real = edges[edge_mask > 0.5]
    out: list[list[tuple[float, float]]] = []
    i = 0
    while i < len(real):
        j = i + 1  # the run real[i:j] chains end to start
        while (j < len(real) and np.array_equal(real[j, 0:2], real[j - 1, 2:4])
               and not (j - i >= 3 and np.array_equal(real[j - 1, 2:4], real[i, 0:2]))):
            j += 1  # extend until the run closes on its first vertex
        run = real[i:j]
        if len(run) >= 3 and np.array_equal(run[-1, 2:4], run[0, 0:2]):
            out.append([(float(x), float(y)) for x, y in run[:, 0:2]])
        else:
            out += [[(float(e[0]), float(e[1])), (float(e[2]), float(e[3]))] for e in run]
        i = j
    return out


class ORCAPolicy(CrowdNavPolicy):
    """The robot runs ORCA (RVO2 through ``pyrvo``) towards its goal (docs/agents.md, "The methods").

    Every real human in the observation is an RVO2 agent with its observed velocity and zero
    preferred velocity (the robot cannot know their goals), max speed ``config.human_v_pref``;
    the robot prefers to head to its goal at v_pref (slowing within 1 m). ``safety_margin`` (m)
    is added to every radius, on top of ``config.orca.radius_margin`` (0 is the paper's ORCA row;
    0.15 the imitation-learning demonstrator; 0.2 the RGL test script's default). The ORCA
    velocity is returned as the normalised command (velocity / v_pref) for a Box action space, or
    mapped to the discrete action whose velocity is nearest (Euclidean, m/s) for Discrete(81).
    Static obstacle edges in the observation (worlds with obstacles) are RVO2 obstacles for the
    robot (see :meth:`orca_velocity`). Stateless between decisions.
    """

    method = "orca"

    def __init__(self, observation_space, action_space, config=None, seed=None, safety_margin: float = 0.0) -> None:
        super().__init__(observation_space, action_space, config, seed)
        if isinstance(safety_margin, bool) or not isinstance(safety_margin, (int, float)) or not safety_margin >= 0:
            raise ValueError(f"safety_margin must be a number >= 0 (m), got {safety_margin!r}")
        self.safety_margin = float(safety_margin)

    def settings(self) -> dict[str, Any]:
        return {**super().settings(), "safety_margin": self.safety_margin}

    def orca_velocity(self, robot: np.ndarray, humans: np.ndarray, mask: np.ndarray,
                      obstacles: np.ndarray | None = None, obstacle_mask: np.ndarray | None = None) -> np.ndarray:
        """One observation (robot (9,), humans (N, 5), mask (N,)) -> ORCA velocity (2,) m/s.

        obstacles (M, 4), obstacle_mask (M,): the observation's static edges (world frame, m), if the
        world has any. They enter the RVO2 simulation as obstacles (closed chains of edges as one
        convex polygon, every other edge as a two-vertex obstacle), so the robot keeps its padded
        radius off them within ``orca.time_horizon_obst``; without them the robot ignores walls."""
        if (obstacles is None) != (obstacle_mask is None):
            raise ValueError("obstacles and obstacle_mask must be given together")
        cfg, o = self.config, self.config.orca
        params = (o.neighbor_dist, o.max_neighbors, o.time_horizon, o.time_horizon_obst)
        pad = o.radius_margin + self.safety_margin
        v_pref = float(robot[7])
        sim = pyrvo.RVOSimulator(cfg.time_step, *params, float(cfg.human_radius + pad), float(cfg.human_v_pref))
        sim.add_agent((float(robot[0]), float(robot[1])), *params, float(robot[4]) + pad, v_pref,
                      (float(robot[2]), float(robot[3])))
        for h in humans[mask > 0.5].tolist():
            sim.add_agent((h[0], h[1]), *params, h[4] + pad, float(cfg.human_v_pref), (h[2], h[3]))
            sim.set_agent_pref_velocity(sim.get_num_agents() - 1, (0.0, 0.0))
        if obstacles is not None:
            vertex_lists = obstacle_vertex_lists(obstacles, obstacle_mask)
            for vertices in vertex_lists:
                sim.add_obstacle(vertices)
            if vertex_lists:
                sim.process_obstacles()
        pref = preferred_velocity(robot[None, 0:2].astype(np.float64), robot[None, 5:7].astype(np.float64),
                                  np.array([v_pref]))
        sim.set_agent_pref_velocity(0, tuple(pref[0].tolist()))
        sim.do_step()
        return np.array(sim.get_agent_velocity(0).to_tuple(), dtype=np.float64)

    def velocity_to_action(self, vel: np.ndarray, theta: float) -> np.ndarray | int:
        """An ORCA velocity (2,) m/s of a robot heading ``theta`` (rad) as an action of this policy's
        action space: the nearest of the 81 discrete actions, or the normalised continuous command."""
        if self.discrete:
            if self.config.kinematics == "holonomic":
                table_vel = self.action_table
            else:
                h = theta + self.action_table[:, 1]
                table_vel = self.action_table[:, :1] * np.stack([np.cos(h), np.sin(h)], axis=1)
            return int(np.argmin(np.sum((table_vel - vel) ** 2, axis=1)))
        if self.config.kinematics == "holonomic":
            action = vel
        else:
            turn = (math.atan2(vel[1], vel[0]) - theta + math.pi) % (2 * math.pi) - math.pi
            action = np.array([math.hypot(vel[0], vel[1]), float(np.clip(turn, -UNICYCLE_MAX_TURN, UNICYCLE_MAX_TURN))])
        return action_to_normalized(self.config.kinematics, action, self.config.robot_v_pref)

    def _predict(self, observation, deterministic: bool = False) -> torch.Tensor:
        robot, humans, mask = (t.cpu().numpy().astype(np.float64) for t in self.observation_tensors(observation))
        if "obstacles" in observation:
            edges = _as_tensor(observation["obstacles"]).cpu().numpy().astype(np.float64).reshape(len(robot), -1, 4)
            edge_mask = _as_tensor(observation["obstacle_mask"]).cpu().numpy().reshape(len(robot), -1)
            obstacle_args = list(zip(edges, edge_mask))
        else:
            obstacle_args = [(None, None)] * len(robot)
        out = [self.velocity_to_action(self.orca_velocity(r, h, m, *o), float(r[8]))
               for r, h, m, o in zip(robot, humans, mask, obstacle_args)]
        return torch.as_tensor(np.array(out), dtype=torch.long if self.discrete else torch.float32)


# ---------------------------------------------------------------------- planning policies
class PlanningPolicy(CrowdNavPolicy):
    """A value network plus a transition model, acting through the d-step :class:`Planner`.

    depth, width: planning depth and clipping width (None = all actions); change them later
    with :meth:`set_planning` or per call of :meth:`plan`. mask_terminal: see :class:`Planner`.
    obstacle_nodes (RGL-Linear, MP-RGL): the value network's graph has obstacle-edge nodes within
    ``obstacle_range`` m (see :class:`~rgl_agent.nets.MPRGLValueNetwork`; docs/agents.md,
    "Obstacle nodes"); off by default, the paper's networks. In worlds with obstacles the planner's
    reward model counts obstacle contacts as collisions whatever this setting.
    Hooks for training: :meth:`value_of_actions` (batched one-step scores of all 81 actions),
    :meth:`plan` (the full search), :meth:`act` (epsilon-greedy with the policy's own RNG).
    """

    default_depth: ClassVar[int] = 1
    default_width: ClassVar[int | None] = None
    #: whether the value network can have obstacle nodes (the relational-graph ones)
    supports_obstacle_nodes: ClassVar[bool] = True

    def __init__(
        self,
        observation_space,
        action_space,
        config=None,
        seed=None,
        depth: int | None = None,
        width: int | None = -1,
        mask_terminal: bool = False,
        obstacle_nodes: bool = False,
        obstacle_range: float = DEFAULT_OBSTACLE_RANGE,
    ) -> None:
        super().__init__(observation_space, action_space, config, seed)
        self.obstacle_nodes, self.obstacle_range = check_obstacle_options(obstacle_nodes, obstacle_range)
        if self.obstacle_nodes and not self.supports_obstacle_nodes:
            raise ValueError(f"{self.method} has no obstacle nodes (obstacle_nodes=True applies to rgl-linear and "
                             f"the mp-rgl methods)")
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(self.np_random.integers(2**62)))
            self.value_net = self._build_value_net()
            self.motion_net = self._build_motion_net()
        cfg = self.config
        self.model = self._build_model()
        self.planner = Planner(
            self.value_net, self.model, RewardFunction.from_config(cfg), self.action_table, cfg.gamma_step,
            depth=self.default_depth if depth is None else depth,
            width=self.default_width if width == -1 else width,
            mask_terminal=mask_terminal,
        )
        self.eval()

    # subclasses build their parts
    def _build_value_net(self) -> torch.nn.Module:
        raise NotImplementedError

    def _build_motion_net(self) -> MotionNetwork | RobotCentricMotionNetwork | None:
        return None

    def _build_model(self) -> TransitionModel:
        return LinearModel(self.config.kinematics, self.config.time_step)

    @property
    def depth(self) -> int:
        return self.planner.depth

    @property
    def width(self) -> int:
        return self.planner.width

    def set_planning(self, depth: int | None = None, width: int | None = -1) -> None:
        """Change the planning depth and/or width (width None = all actions; -1 keeps it)."""
        d = self.planner.depth if depth is None else depth
        w = self.planner.width if width == -1 else width
        self.planner.depth, self.planner.width = self.planner._check(d, w)

    def settings(self) -> dict[str, Any]:
        return {**super().settings(), "depth": self.planner.depth, "width": self.planner.width,
                "mask_terminal": self.planner.mask_terminal, "obstacle_nodes": self.obstacle_nodes,
                "obstacle_range": self.obstacle_range}

    @property
    def forward_calls_per_decision(self) -> int:
        """Network forward passes per decision (whatever the batch size)."""
        return self.planner.calls_per_decision()

    # ------------------------------------------------------------------ acting
    def plan(self, observation: dict[str, Any], depth: int | None = None, width: int | None = None) -> PlanResult:
        """The search for one observation or a batch (dict of NumPy arrays or tensors)."""
        robot, humans, mask = self.observation_tensors(observation)
        obstacles = self.obstacle_tensors(observation)
        edges, edge_mask = (None, None) if obstacles is None else (t.to(self.device) for t in obstacles)
        with torch.no_grad():
            return self.planner.plan(robot.to(self.device), humans.to(self.device), mask.to(self.device), depth, width,
                                     obstacles=edges, obstacle_mask=edge_mask)

    def value_of_actions(self, observation: dict[str, Any]) -> torch.Tensor:
        """One-step scores R_hat + gamma_step V(s') of all 81 actions, (B, 81) (batched)."""
        robot, humans, mask = self.observation_tensors(observation)
        with torch.no_grad():
            return self.planner.expand(robot, humans, mask, self.obstacle_tensors(observation)).score

    def act(self, observation: dict[str, Any], epsilon: float = 0.0) -> np.ndarray:
        """Action indices (B,): the planner's, or with probability epsilon a uniformly random one
        (drawn from the policy's own ``np_random``)."""
        index = self.plan(observation).action.cpu().numpy()
        explore = self.np_random.random(index.shape[0]) < epsilon
        random = self.np_random.integers(0, N_ACTIONS, index.shape[0])
        return np.where(explore, random, index)

    def _predict(self, observation, deterministic: bool = False) -> torch.Tensor:
        robot, humans, mask = self.observation_tensors(observation)
        obstacles = self.obstacle_tensors(observation)
        edges, edge_mask = (None, None) if obstacles is None else obstacles
        return self._to_env_actions(self.planner.plan(robot, humans, mask, obstacles=edges,
                                                      obstacle_mask=edge_mask).action)

    def _predict_one(self, robot: np.ndarray, humans: np.ndarray, mask: np.ndarray, obstacles: np.ndarray | None = None,
                     obstacle_mask: np.ndarray | None = None) -> np.ndarray | None:
        """The planner's NumPy search where it has one (see :meth:`Planner.plan_one`)."""
        index = self.planner.plan_one(robot, humans, mask, obstacles, obstacle_mask)
        if index is None:
            return None
        return np.array(index, dtype=np.int64) if self.discrete else self._command_table_t[index].numpy().copy()

    def explain(self, observation: dict[str, Any]) -> dict[str, Any]:
        """What a visualisation needs about the decision for ``observation`` (batched, B first):

        ``action`` (B,), ``action_values`` (B, 81) one-step scores, ``planned_values`` (B, 81)
        d-step values of the expanded actions (NaN elsewhere), ``plan_actions`` (B, d),
        ``predicted_humans`` (B, d, N, 5) along the chosen plan, ``value`` (B,) V(s) of the
        current state, ``forward_calls``; plus ``relation`` (B, N+1, N+1) for relational-graph
        value networks, ``attention`` (B, N) for SARL, ``motion_relation`` for MP-RGL's f_P.
        With obstacle nodes ``relation`` is (B, N+1+O, N+1+O), the obstacle nodes last (node
        N + 1 + e is row e of the observation's edges), and ``obstacles`` (B, O, 4),
        ``obstacle_mask`` (B, O) are those edges, what the obstacle nodes are drawn at.
        All NumPy arrays.
        """
        robot, humans, mask = self.observation_tensors(observation)
        obstacles = self.obstacle_tensors(observation)
        edges, edge_mask = (None, None) if obstacles is None else obstacles
        with torch.no_grad():
            r = self.planner.plan(robot, humans, mask, obstacles=edges, obstacle_mask=edge_mask)
            out: dict[str, Any] = {
                "action": r.action, "action_values": r.action_values, "planned_values": r.planned_values,
                "plan_actions": r.plan_actions, "predicted_humans": r.predicted_humans,
            }
            if self.obstacle_nodes:
                out.update(self.value_net.explain(robot, humans, mask, edges, edge_mask))
                if edges is not None:
                    out["obstacles"], out["obstacle_mask"] = edges, edge_mask
            else:
                out.update(self.value_net.explain(robot, humans, mask))
            if self.motion_net is not None:
                out["motion_relation"] = self.motion_net(robot, humans, mask)[1]
        out = {k: v.cpu().numpy() for k, v in out.items()}
        out["forward_calls"] = r.forward_calls
        return out


class LMSARLLinearPolicy(PlanningPolicy):
    """LM-SARL-Linear: SARL value network with the local map, linear humans, one-step look-ahead."""

    method = "lm-sarl-linear"
    supports_obstacle_nodes = False

    def _build_value_net(self) -> torch.nn.Module:
        return SARLValueNetwork(with_local_map=True, unicycle=self.config.kinematics == "unicycle")


class RGLLinearPolicy(PlanningPolicy):
    """RGL-Linear: relational graph value network on robot-centric features, linear humans,
    one-step look-ahead."""

    method = "rgl-linear"

    def _build_value_net(self) -> torch.nn.Module:
        return RGLLinearValueNetwork(unicycle=self.config.kinematics == "unicycle", obstacle_nodes=self.obstacle_nodes,
                                     obstacle_range=self.obstacle_range)


#: What MP-RGL's f_V reads: ``world`` (the paper's: raw world-frame states) or ``robot-centric``
#: (RGL-Linear's value network on the robot-centric transform).
VALUE_FRAMES = ("world", "robot-centric")
#: What MP-RGL's f_P reads and predicts in: ``world`` (the paper's: raw world-frame states) or
#: ``robot-centric`` (:class:`~rgl_agent.nets.RobotCentricMotionNetwork`: the humans in the frame
#: with its origin at the robot and its x axis towards the goal, predictions mapped back to the
#: world frame for the planner).
MOTION_FRAMES = ("world", "robot-centric")


class MPRGLPolicy(PlanningPolicy):
    """MP-RGL: f_V and f_P, two relational graph models, planning with the learned motion model.

    value_frame: one of :data:`VALUE_FRAMES`; ``robot-centric`` swaps f_V for
    :class:`~rgl_agent.nets.RGLLinearValueNetwork`. motion_frame: one of :data:`MOTION_FRAMES`;
    ``robot-centric`` swaps f_P for :class:`~rgl_agent.nets.RobotCentricMotionNetwork`. Both
    default to ``world`` (the paper's MP-RGL; policy files saved without a frame load as world).
    With both robot-centric the policy's actions do not depend on where the world's origin is
    nor on how the world is rotated (up to float rounding; holonomic actions, world velocities,
    rotate with it, so only rotations by multiples of 2 pi / 16 map the action set onto itself).
    With unicycle kinematics the heading feature theta - atan2(goal - robot) is not wrapped to one
    period, so a rotation can move it by 2 pi and change the decision."""

    def __init__(self, observation_space, action_space, config=None, seed=None, depth: int | None = None,
                 width: int | None = -1, mask_terminal: bool = False, value_frame: str = "world",
                 motion_frame: str = "world", obstacle_nodes: bool = False,
                 obstacle_range: float = DEFAULT_OBSTACLE_RANGE) -> None:
        if value_frame not in VALUE_FRAMES:
            raise ValueError(f"value_frame must be one of {list(VALUE_FRAMES)}, got {value_frame!r}")
        if motion_frame not in MOTION_FRAMES:
            raise ValueError(f"motion_frame must be one of {list(MOTION_FRAMES)}, got {motion_frame!r}")
        self.value_frame = value_frame
        self.motion_frame = motion_frame
        super().__init__(observation_space, action_space, config, seed, depth, width, mask_terminal, obstacle_nodes,
                         obstacle_range)

    def settings(self) -> dict[str, Any]:
        return {**super().settings(), "value_frame": self.value_frame, "motion_frame": self.motion_frame}

    def _build_value_net(self) -> torch.nn.Module:
        if self.value_frame == "robot-centric":
            return RGLLinearValueNetwork(unicycle=self.config.kinematics == "unicycle",
                                         obstacle_nodes=self.obstacle_nodes, obstacle_range=self.obstacle_range)
        return MPRGLValueNetwork(obstacle_nodes=self.obstacle_nodes, obstacle_range=self.obstacle_range)

    def _build_motion_net(self) -> MotionNetwork | RobotCentricMotionNetwork:
        if self.motion_frame == "robot-centric":
            return RobotCentricMotionNetwork(unicycle=self.config.kinematics == "unicycle")
        return MotionNetwork()

    def _build_model(self) -> TransitionModel:
        return LearnedModel(self.motion_net, self.config.kinematics, self.config.time_step)


class MPRGLOnestepPolicy(MPRGLPolicy):
    """MP-RGL-Onestep: d = 1, all 81 actions scored."""

    method = "mp-rgl-onestep"
    default_depth, default_width = 1, None


class MPRGLMultistepPolicy(MPRGLPolicy):
    """MP-RGL-Multistep: d = 2, w = 2."""

    method = "mp-rgl-multistep"
    default_depth, default_width = 2, 2


class MPRGLRobotCentricPolicy(MPRGLPolicy):
    """MP-RGL-Multistep, robot-centric (d = 2, w = 2): f_V and f_P both read the robot-centric
    frame (``value_frame`` and ``motion_frame`` are ``robot-centric`` and cannot be changed; the
    world-frame variants are ``mp-rgl-multistep`` with those settings)."""

    method = "mp-rgl-rc"
    default_depth, default_width = 2, 2

    def __init__(self, observation_space, action_space, config=None, seed=None, depth: int | None = None,
                 width: int | None = -1, mask_terminal: bool = False, value_frame: str = "robot-centric",
                 motion_frame: str = "robot-centric", obstacle_nodes: bool = False,
                 obstacle_range: float = DEFAULT_OBSTACLE_RANGE) -> None:
        for name, frame in (("value_frame", value_frame), ("motion_frame", motion_frame)):
            if frame != "robot-centric":
                raise ValueError(f"{self.method} reads the robot-centric frame in both networks: {name} must be "
                                 f"'robot-centric', got {frame!r} (use mp-rgl-multistep for other frames)")
        super().__init__(observation_space, action_space, config, seed, depth, width, mask_terminal,
                         value_frame, motion_frame, obstacle_nodes, obstacle_range)


POLICY_CLASSES: dict[str, type[CrowdNavPolicy]] = {
    c.method: c for c in (ORCAPolicy, LMSARLLinearPolicy, RGLLinearPolicy, MPRGLOnestepPolicy, MPRGLMultistepPolicy,
                          MPRGLRobotCentricPolicy)
}
POLICY_NAMES: tuple[str, ...] = tuple(POLICY_CLASSES)


def make_policy(name: str, observation_space: spaces.Dict, action_space: spaces.Space, **kwargs: Any) -> CrowdNavPolicy:
    """Build the policy ``name`` (one of :data:`POLICY_NAMES`) for the given spaces.

    kwargs go to the policy's constructor: ``config`` (CrowdNavConfig), ``seed``; ``depth``,
    ``width``, ``mask_terminal`` for the planning policies (``obstacle_nodes``, ``obstacle_range``
    for RGL-Linear and MP-RGL); ``value_frame``, ``motion_frame`` for the MP-RGL ones;
    ``safety_margin`` for ORCA."""
    if name not in POLICY_CLASSES:
        raise ValueError(f"unknown policy {name!r}; valid names are {list(POLICY_NAMES)}")
    return POLICY_CLASSES[name](observation_space, action_space, **kwargs)


def _tensors_digest(tensors: dict[str, torch.Tensor]) -> str:
    """SHA-256 over the tensors' names, dtypes, shapes and bytes, in name order (safetensors
    itself has no checksum: flipped bytes in the data would load as other weights)."""
    import hashlib

    h = hashlib.sha256()
    for name in sorted(tensors):
        t = tensors[name].detach().cpu().contiguous()
        h.update(f"{name}|{t.dtype}|{tuple(t.shape)}|".encode())
        h.update(t.view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    return h.hexdigest()


def _check_version(path: Path, saved: Any) -> None:
    """A file from another major version is refused; another minor/patch version warns."""
    import warnings

    ours = _package_version()
    if not isinstance(saved, str) or not saved.split(".")[0].isdigit():
        raise PolicyFileError(f"{path}: package_version {saved!r} is not a version string")
    if saved.split(".")[0] != ours.split(".")[0]:
        raise PolicyFileError(f"{path}: saved by rgl_agent {saved}, this is rgl_agent {ours} (another major version)")
    if saved != ours:
        warnings.warn(f"{path}: saved by rgl_agent {saved}, loading with rgl_agent {ours}", UserWarning, stacklevel=3)


def read_safetensors(path: Path, what: str) -> tuple[dict[str, str], dict[str, torch.Tensor]]:
    """(header metadata, tensors) of the safetensors file at ``path`` (no code runs: safetensors
    holds data only). FileNotFoundError naming ``what`` when there is no such file; PolicyFileError
    when it is not a readable safetensors file."""
    from safetensors import SafetensorError, safe_open

    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such {what}")
    try:
        with safe_open(str(path), framework="pt", device="cpu") as f:
            return f.metadata() or {}, {k: f.get_tensor(k) for k in f.keys()}
    except (SafetensorError, OSError, RuntimeError, ValueError) as e:
        raise PolicyFileError(f"{path}: not a readable safetensors file (corrupt or truncated?): {e}") from e


def load_policy(
    path: str | os.PathLike,
    device: str | torch.device = "cpu",
    observation_space: spaces.Dict | None = None,
    action_space: spaces.Space | None = None,
    expect_class: type[CrowdNavPolicy] | None = None,
) -> CrowdNavPolicy:
    """Load any policy saved by :meth:`CrowdNavPolicy.save` (see there for the checks)."""
    path = Path(path)
    header, tensors = read_safetensors(path, "policy file")
    if _META_KEY not in header:
        raise PolicyFileError(f"{path}: not an rgl_agent policy file (no {_META_KEY!r} metadata in the header)")
    try:
        meta = json.loads(header[_META_KEY])
    except json.JSONDecodeError as e:
        raise PolicyFileError(f"{path}: the {_META_KEY!r} metadata is not valid JSON: {e}") from e
    if not isinstance(meta, dict) or meta.get("format") != FORMAT_NAME:
        found = meta.get("format") if isinstance(meta, dict) else meta
        raise PolicyFileError(f"{path}: metadata format is {found!r}, expected {FORMAT_NAME!r}")
    version = meta.get("format_version")
    if version not in (1, FORMAT_VERSION):
        raise PolicyFileError(f"{path}: format_version {version!r}, this rgl_agent reads 1 and {FORMAT_VERSION}")
    required = ("method", "config", "settings", "observation_layout", "action_space", "package_version")
    missing = [k for k in required + (("sha256",) if version >= 2 else ()) if k not in meta]
    if missing:
        raise PolicyFileError(f"{path}: metadata lacks {missing}")
    _check_version(path, meta["package_version"])
    method = meta["method"]
    if method not in POLICY_CLASSES:
        raise PolicyFileError(f"{path}: unknown method {method!r}; valid are {list(POLICY_NAMES)}")
    cls = POLICY_CLASSES[method]
    if expect_class is not None and not issubclass(cls, expect_class):
        wanted = expect_class.method or expect_class.__name__
        raise PolicyFileError(f"{path}: holds a {method!r} policy, not a {wanted!r} one")
    layout = meta["observation_layout"]
    if not isinstance(layout, dict):
        raise PolicyFileError(f"{path}: observation_layout must be a JSON object, got {layout!r}")
    for key in ("robot", "humans", "frame"):
        if layout.get(key) != OBSERVATION_LAYOUT[key]:
            raise PolicyFileError(
                f"{path}: observation layout mismatch for {key!r}: file has {layout.get(key)!r}, "
                f"this package uses {OBSERVATION_LAYOUT[key]!r}"
            )
    try:
        config = CrowdNavConfig.from_kwargs(**meta["config"])
    except (TypeError, ValueError) as e:
        raise PolicyFileError(f"{path}: invalid config: {e}") from e
    try:
        if observation_space is None:
            slots = layout["slots"]
            if isinstance(slots, bool) or not isinstance(slots, int) or slots < 0:  # 0: no human slot at all
                raise ValueError(f"slots must be an integer >= 0, got {slots!r}")
            obstacle_slots = layout.get("obstacle_slots", 0)
            if isinstance(obstacle_slots, bool) or not isinstance(obstacle_slots, int) or obstacle_slots < 0:
                raise ValueError(f"obstacle_slots must be an integer >= 0, got {obstacle_slots!r}")
            observation_space = make_observation_space(config, slots, obstacle_slots)
        if action_space is None:
            action_space = _action_space_from_json(meta["action_space"])
    except (KeyError, TypeError, ValueError) as e:
        raise PolicyFileError(f"{path}: invalid observation_layout / action_space metadata: {e!r}") from e
    try:
        policy = cls(observation_space, action_space, config=config, **meta["settings"])
    except (TypeError, ValueError) as e:
        raise PolicyFileError(f"{path}: cannot rebuild the {method!r} policy from its settings: {e}") from e
    own = policy.state_dict()
    unexpected = sorted(set(tensors) - set(own))
    absent = sorted(set(own) - set(tensors))
    shapes = [f"{k}: file {tuple(tensors[k].shape)} vs model {tuple(own[k].shape)}"
              for k in sorted(set(own) & set(tensors)) if tensors[k].shape != own[k].shape]
    if unexpected or absent or shapes:
        raise PolicyFileError(
            f"{path}: weights do not match the {method!r} network: missing {absent}, unexpected {unexpected}, "
            f"shape mismatches {shapes}"
        )
    bad = sorted(k for k, t in tensors.items() if t.is_floating_point() and not bool(torch.isfinite(t).all()))
    if bad:
        raise PolicyFileError(f"{path}: non-finite (NaN or inf) weights in {bad}")
    if version >= 2 and _tensors_digest(tensors) != meta["sha256"]:
        raise PolicyFileError(
            f"{path}: checksum mismatch: the weights are not the ones that were saved (corrupt file?)")
    policy.load_state_dict(tensors)
    return policy.to(device)
