"""d-step planning with action clipping (Value Prediction Networks; docs/agents.md, "The d-step planner").

    V^1(s) = f_V(s)
    V^d(s) = (1/d) V^1(s) + ((d-1)/d) max_{a in top-w(s)} [R_hat(s, a, s') + gamma_step V^(d-1)(s')]
    act(s) = argmax_{a in top-w(s)} R_hat(s, a, s') + gamma_step V^d(s')

where s' is the model's prediction for action a and top-w(s) are the w actions with the best
one-step score R_hat(s, a, s') + gamma_step V^1(s'). With depth 1 the action is the argmax of the
one-step score over all actions.

Batched level by level: a node's K candidate actions (and all nodes of a level, and all
observations of a batch) go through the value network in one forward pass; the humans'
prediction is computed once per node (it does not depend on the robot's action). R_hat is the
env's own :class:`crowdnav_env.reward.RewardFunction` on the predicted step: d_min is the
continuous-time closest approach (:func:`crowdnav_env.geometry.min_boundary_distance`) of the robot
moving with the candidate velocity and every real human moving from its current position with
its *predicted* velocity (the simulator's convention: humans move with their new velocity during
the step); the goal is reached when |p + v dt - g| < r_robot.

In worlds with static obstacles, :meth:`Planner.plan` takes the observation's ``obstacles`` (B, O, 4)
and ``obstacle_mask`` (B, O) too; every node of the search inherits its observation's edges. R_hat
then follows the env's rule (:mod:`rgl_agent.obstacle_reward`): a candidate step whose swept robot
disc touches an obstacle edge is a collision; discomfort reads the humans only. A value network with
obstacle nodes (``obstacle_nodes``) also reads the edges; other value networks ignore them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from crowdnav_env.geometry import min_boundary_distance
from crowdnav_env.reward import RewardFunction

from .lean import lean_motion, lean_value, node_padding
from .lean_numpy import numpy_motion, numpy_value
from .models import LearnedModel, LinearModel, TransitionModel
from .numpy_search import NumpySearch
from .obstacle_reward import contact_gaps, reward_distance

__all__ = ["MAX_TREE_STATES", "Expansion", "NodeObstacles", "PlanResult", "Planner"]

#: The static obstacle edges of M search nodes: (edges (M, O, 4) x1, y1, x2, y2 in m, mask (M, O)),
#: or None in a world without obstacles.
NodeObstacles = tuple[torch.Tensor, torch.Tensor] | None


#: Largest search tree accepted: successor states evaluated per observation and decision,
#: n_actions * (1 + w + ... + w^(d-1)) (Multistep d=2, w=2: 243; d=3 with all 81 actions: 538,083).
MAX_TREE_STATES = 100_000
#: Largest (nodes x actions x humans) geometry the lean torch path computes in NumPy: below it
#: NumPy's lower per-op cost wins, above it torch's faster broadcasting loops do (measured on CPU:
#: 55 against 131 us at 405 elements, 234 against 236 us at 6480, 425 against 339 us at 12960).
NUMPY_REWARD_MAX = 4096


@dataclass
class Expansion:
    """One-step look-ahead of M nodes over K actions.

    reward (M, K): R_hat. done (M, K) bool: predicted collision or success. values (M, K):
    V^1 of the successors. score (M, K): R_hat + gamma_step * V^1 (bootstrap masked at predicted
    terminals when the planner's ``mask_terminal`` is set). next_robot (M, K, 9): successor robot
    states. next_humans (M, N, 5): the predicted humans, shared by the node's K successors.
    """

    reward: torch.Tensor
    done: torch.Tensor
    values: torch.Tensor
    score: torch.Tensor
    next_robot: torch.Tensor
    next_humans: torch.Tensor


@dataclass
class PlanResult:
    """The outcome of one batched decision (B observations, K actions, depth d).

    action (B,) long: chosen action indices. action_values (B, K): one-step scores
    R_hat + gamma_step V(s') of every action. planned_values (B, K): R_hat + gamma_step V^d(s') of
    the top-w actions the search expanded, NaN elsewhere (equal to action_values when d = 1).
    plan_actions (B, d): action indices along the chosen plan (the first is ``action``).
    predicted_humans (B, d, N, 5): predicted human states after each step of the chosen plan.
    forward_calls: network forward passes this decision made (for the whole batch).
    """

    action: torch.Tensor
    action_values: torch.Tensor
    planned_values: torch.Tensor
    plan_actions: torch.Tensor
    predicted_humans: torch.Tensor
    forward_calls: int


class Planner:
    """Batched d-step planner over a discrete action table.

    value_net: maps (robot (M, K, 9), humans (M, N, 5), mask (M, N)) to values (M, K).
    model: the transition model (robot kinematics + human prediction).
    reward_fn: the env's reward function (same config as the env).
    actions: (K, 2) continuous actions (``crowdnav_env.kinematics.action_table``).
    gamma_step: per-step discount (``CrowdNavConfig.gamma_step``).
    depth, width: planning depth d >= 1 and clipping width w >= 1 (None: all K actions);
    both can be overridden per call of :meth:`plan`.
    mask_terminal: drop the bootstrap gamma_step V(s') after a predicted collision or success
    (off by default, as in the originals).
    chunk_graphs: the value network sees at most this many successor states per forward call
    (larger levels are split by node; measured ~1.6x faster than one huge call on CPU because
    the intermediates stay in cache). ``forward_calls`` counts the calls actually made.
    reference: search with the modules' own ``forward`` under ``torch.no_grad`` (the original,
    unoptimised path; the tests and the speed benchmark compare against it) instead of the lean
    paths: one observation on the CPU with MP-RGL's or RGL-Linear's networks goes through the
    NumPy float32 search of :mod:`rgl_agent.numpy_search` (torch's per-op cost exceeds the
    arithmetic at that size), everything else through the lean torch kernels of
    :mod:`rgl_agent.lean` under ``torch.inference_mode``. All paths give the same actions; values
    agree to float32 rounding. Can be overridden per call of :meth:`plan`.
    """

    def __init__(
        self,
        value_net: nn.Module,
        model: TransitionModel,
        reward_fn: RewardFunction,
        actions: np.ndarray | torch.Tensor,
        gamma_step: float,
        depth: int = 1,
        width: int | None = None,
        mask_terminal: bool = False,
        chunk_graphs: int = 2048,
        reference: bool = False,
    ) -> None:
        self.value_net = value_net
        self.model = model
        self.reward_fn = reward_fn
        self.actions = torch.as_tensor(np.asarray(actions), dtype=torch.float32)
        if self.actions.ndim != 2 or self.actions.shape[1] != 2:
            raise ValueError(f"actions must have shape (K, 2), got {tuple(self.actions.shape)}")
        self.gamma_step = float(gamma_step)
        self.time_step = model.time_step
        self.depth, self.width = self._check(depth, width)
        if not isinstance(mask_terminal, bool):
            raise TypeError(f"mask_terminal must be True or False, got {mask_terminal!r}")
        self.mask_terminal = mask_terminal
        self.chunk_graphs = int(chunk_graphs)
        if not isinstance(reference, bool):
            raise TypeError(f"reference must be True or False, got {reference!r}")
        self.reference = reference
        self._calls = 0
        self._lean_for: tuple[object, object] | None = None  # the modules the lean evaluators were built for
        self._lean = (None, None)
        self._numpy_for: tuple[object, object] | None = None  # the modules the NumPy search was built for
        self._numpy: NumpySearch | None = None

    @property
    def n_actions(self) -> int:
        return int(self.actions.shape[0])

    def _check(self, depth: int, width: int | None) -> tuple[int, int]:
        if isinstance(depth, bool) or not isinstance(depth, int) or depth < 1:
            raise ValueError(f"depth must be an integer >= 1, got {depth!r}")
        if width is None:
            width = self.n_actions
        if isinstance(width, bool) or not isinstance(width, int) or width < 1:
            raise ValueError(f"width must be an integer >= 1 or None, got {width!r}")
        width = min(width, self.n_actions)
        states = self.n_actions * sum(width**level for level in range(depth))
        if states > MAX_TREE_STATES:
            raise ValueError(
                f"depth={depth}, width={width} would evaluate {states:,} successor states per decision "
                f"(at most {MAX_TREE_STATES:,}); lower depth or width"
            )
        return depth, width

    def calls_per_decision(self, depth: int | None = None, width: int | None = None, batch: int = 1) -> int:
        """Network forward calls of one decision over ``batch`` observations: d expansions, each
        one model call plus the value calls (one unless a level exceeds ``chunk_graphs``)."""
        d, w = self._check(self.depth if depth is None else depth, self.width if width is None else width)
        k = self.n_actions
        per_call = max(1, self.chunk_graphs // k)
        nodes = [batch * w**level for level in range(d)]  # nodes expanded at each level
        return sum(self.model.network_calls + -(-m // per_call) for m in nodes)

    # ------------------------------------------------------------------ one step
    def rewards(
        self,
        robot: torch.Tensor,
        humans: torch.Tensor,
        mask: torch.Tensor,
        next_humans: torch.Tensor,
        vel: torch.Tensor,
        obstacles: NodeObstacles = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """R_hat and predicted terminal flags, both (M, K).

        robot (M, 9), humans (M, N, 5) at the node, mask (M, N), next_humans (M, N, 5) predicted,
        vel (M, K, 2) the robot's velocity for each candidate action; obstacles: the nodes' edges
        (:data:`NodeObstacles`)."""
        dt = self.time_step
        d = min_boundary_distance(
            robot[:, None, None, 0:2], vel[:, :, None, :], robot[:, None, None, 4],
            humans[:, None, :, 0:2], next_humans[:, None, :, 2:4], humans[:, None, :, 4],
            dt,
        )  # (M, K, N)
        d = d.masked_fill(~(mask > 0.5)[:, None, :], math.inf)
        # no human slot (N = 0): nothing to collide with, on the device and in the dtype of the step
        min_dist = d.min(dim=-1).values if d.shape[-1] else vel.new_full(vel.shape[:2], math.inf)
        end = robot[:, None, 0:2] + vel * dt
        if obstacles is not None:
            gaps = self._contact_gaps(robot, end, obstacles)
            min_dist = reward_distance(min_dist, gaps)
        gap = end - robot[:, None, 5:7]
        reached = torch.sqrt(gap[..., 0] ** 2 + gap[..., 1] ** 2) < robot[:, None, 4]
        return self.reward_fn(min_dist, reached), (min_dist < 0.0) | reached

    @staticmethod
    def _contact_gaps(robot: torch.Tensor, end: torch.Tensor, obstacles: tuple[torch.Tensor, torch.Tensor]
                      ) -> np.ndarray:
        """The swept-disc obstacle gaps (M, K) (float64 NumPy, m; exact where negative) of the steps
        robot (M, 9) -> end (M, K, 2) against the nodes' edges
        (:func:`~rgl_agent.obstacle_reward.contact_gaps`)."""
        edges, edge_mask = (t.detach().cpu().numpy() for t in obstacles)
        r = robot.detach().cpu().numpy()
        return contact_gaps(r[:, 0:2], end.detach().cpu().numpy(), r[:, 4], edges, edge_mask > 0.5)

    def expand(self, robot: torch.Tensor, humans: torch.Tensor, mask: torch.Tensor,
               obstacles: NodeObstacles = None) -> Expansion:
        """One-step look-ahead of M nodes: robot (M, 9), humans (M, N, 5), mask (M, N), obstacles
        (:data:`NodeObstacles`), through the modules' own ``forward`` (the reference path; autograd
        follows the caller's mode)."""
        next_humans = self.model.predict_humans(robot, humans, mask)
        next_robot, vel = self.model.step_robot(robot, self.actions)
        reward, done = self.rewards(robot, humans, mask, next_humans, vel, obstacles)
        values = self._values(next_robot, next_humans, mask, obstacles=obstacles)
        self._calls += self.model.network_calls
        score = reward + self.gamma_step * self._bootstrap(values, done)
        return Expansion(reward, done, values, score, next_robot, next_humans)

    def _lean_evaluators(self):
        """(lean value, lean motion) evaluators for the current modules (either None where
        :mod:`rgl_agent.lean` has none), rebuilt when ``value_net`` or the model changes."""
        motion_net = self.model.network if isinstance(self.model, LearnedModel) else None
        key = (self.value_net, motion_net)
        if self._lean_for is None or self._lean_for[0] is not key[0] or self._lean_for[1] is not key[1]:
            self._lean = (lean_value(self.value_net), lean_motion(motion_net))
            self._lean_for = key
        return self._lean

    def _numpy_search(self) -> NumpySearch | None:
        """The NumPy single-observation search for the current modules, or None where
        :mod:`rgl_agent.lean_numpy` has no kernel for them (rebuilt when a module changes)."""
        motion_net = self.model.network if isinstance(self.model, LearnedModel) else None
        if self._numpy_for is None or self._numpy_for[0] is not self.value_net or self._numpy_for[1] is not motion_net:
            value, motion = numpy_value(self.value_net), numpy_motion(motion_net)
            linear = type(self.model) is LinearModel
            self._numpy = None
            if value is not None and (motion is not None or linear):
                self._numpy = NumpySearch(value, motion, self.model.robot, self.reward_fn, self.actions.numpy(),
                                          self.gamma_step, self.mask_terminal, self.chunk_graphs)
            self._numpy_for = (self.value_net, motion_net)
        return self._numpy

    def _plan_numpy(self, search: NumpySearch, robot: np.ndarray, humans: np.ndarray, mask: np.ndarray,
                    d: int, w: int, obstacles: np.ndarray | None = None, obstacle_mask: np.ndarray | None = None):
        """One observation, robot (9,), humans (N, 5), mask (N,) float32 arrays (obstacles (O, 4),
        obstacle_mask (O,) in worlds with obstacles), through
        :class:`~rgl_agent.numpy_search.NumpySearch` (see :meth:`NumpySearch.plan`)."""
        search.mask_terminal = self.mask_terminal
        out = search.plan(robot, humans, mask, d, w, obstacles, obstacle_mask)
        self._calls = out[-1]
        return out

    def plan_one(self, robot: np.ndarray, humans: np.ndarray, mask: np.ndarray, obstacles: np.ndarray | None = None,
                 obstacle_mask: np.ndarray | None = None) -> int | None:
        """The action index for one observation, robot (9,), humans (N, 5), mask (N,) float32
        NumPy arrays (and its obstacles (O, 4), obstacle_mask (O,) where the world has them), with
        the planner's depth and width, through the NumPy search; None where it does not apply
        (reference planner, no NumPy kernels for these networks), so that the caller goes through
        :meth:`plan`. The policies' ``predict`` uses it to skip the tensors."""
        if self.reference:
            return None
        search = self._numpy_search()
        if search is None or not search.ready():
            return None
        return self._plan_numpy(search, robot, humans, mask, self.depth, self.width, obstacles, obstacle_mask)[0]

    def _expand_lean(self, robot: torch.Tensor, humans: torch.Tensor, mask: torch.Tensor,
                     obstacles: NodeObstacles = None) -> Expansion:
        """:meth:`expand` through the lean kernels; call under ``torch.inference_mode()``."""
        value, motion = self._lean_evaluators()
        pad = node_padding(mask) if value is not None or motion is not None else None
        if motion is not None:
            next_humans = motion(robot, humans, mask, pad)
        else:
            next_humans = self.model.predict_humans(robot, humans, mask)
        next_robot, vel = self.model.step_robot(robot, self.actions)
        if robot.device.type == "cpu" and vel.shape[0] * vel.shape[1] * humans.shape[1] <= NUMPY_REWARD_MAX:
            reward, done = self._rewards_numpy(robot, humans, mask, next_humans, vel, pad is None, obstacles)
        else:
            reward, done = self.rewards(robot, humans, mask, next_humans, vel, obstacles)
        if value is not None and value.obstacle_nodes:  # the lean evaluator reads the mask and the edges
            values = self._values(next_robot, next_humans, mask, value, obstacles)
        elif value is not None:
            values = self._values(next_robot, next_humans, pad, value)
        else:
            values = self._values(next_robot, next_humans, mask, obstacles=obstacles)
        self._calls += self.model.network_calls
        score = reward + self.gamma_step * self._bootstrap(values, done)
        return Expansion(reward, done, values, score, next_robot, next_humans)

    def _rewards_numpy(self, robot: torch.Tensor, humans: torch.Tensor, mask: torch.Tensor, next_humans: torch.Tensor,
                       vel: torch.Tensor, all_real: bool, obstacles: NodeObstacles = None
                       ) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`rewards` on the tensors' NumPy views (CPU only): the same geometry and reward
        function, with NumPy's lower per-op cost on these (M, K, N) arrays. float32 throughout
        (Python scalars do not widen NumPy arrays); the reward is exactly a float32 number (one
        term is nonzero at a time), so the result equals the torch path's bit for bit."""
        r, h, nh, v = robot.numpy(), humans.numpy(), next_humans.numpy(), vel.numpy()
        dt = self.time_step
        d = min_boundary_distance(
            r[:, None, None, 0:2], v[:, :, None, :], r[:, None, None, 4],
            h[:, None, :, 0:2], nh[:, None, :, 2:4], h[:, None, :, 4],
            dt,
        )  # (M, K, N)
        if not all_real:
            d = np.where((mask.numpy() > 0.5)[:, None, :], d, np.float32(np.inf))
        min_dist = d.min(axis=-1) if d.shape[-1] else np.full(v.shape[:2], np.inf, dtype=np.float32)
        end = r[:, None, 0:2] + v * dt
        if obstacles is not None:
            min_dist = reward_distance(min_dist, self._contact_gaps(robot, torch.from_numpy(end), obstacles))
        gap = end - r[:, None, 5:7]
        reached = np.sqrt(gap[..., 0] ** 2 + gap[..., 1] ** 2) < r[:, None, 4]
        reward = np.asarray(self.reward_fn(min_dist, reached), dtype=np.float32)
        return torch.from_numpy(reward), torch.from_numpy((min_dist < 0.0) | reached)

    def _values(self, robot: torch.Tensor, humans: torch.Tensor, mask: torch.Tensor | None,
                net=None, obstacles: NodeObstacles = None) -> torch.Tensor:
        """V of successors robot (M, K, 9), humans (M, N, 5) -> (M, K), chunked by node. ``mask``
        (M, N) goes to ``net`` (default: the value module); a lean evaluator takes the node
        padding of :func:`~rgl_agent.lean.node_padding` (M, 1, N + 1) or None instead.
        ``obstacles`` (:data:`NodeObstacles`) go to a value module with obstacle nodes only."""
        net = self.value_net if net is None else net
        if not getattr(net, "obstacle_nodes", False):
            obstacles = None
        m, k = robot.shape[:2]
        step = max(1, self.chunk_graphs // max(k, 1))
        if m <= step:
            self._calls += 1
            return net(robot, humans, mask) if obstacles is None else net(robot, humans, mask, *obstacles)
        parts = []
        for i in range(0, m, step):
            self._calls += 1
            part_mask = None if mask is None else mask[i : i + step]
            part = (robot[i : i + step], humans[i : i + step], part_mask)
            if obstacles is not None:
                part += tuple(t[i : i + step] for t in obstacles)
            parts.append(net(*part))
        return torch.cat(parts, dim=0)

    def _bootstrap(self, values: torch.Tensor, done: torch.Tensor) -> torch.Tensor:
        return values.masked_fill(done, 0.0) if self.mask_terminal else values

    # ------------------------------------------------------------------ search
    def _select(self, e: Expansion, mask: torch.Tensor, top: torch.Tensor, obstacles: NodeObstacles = None):
        """The successors of the top actions (M, w) as M * w nodes (each inherits its parent's
        obstacles)."""
        m, w = top.shape
        n, f = e.next_humans.shape[1:]  # f named, not -1: a reshape cannot infer it when N = 0
        robot = e.next_robot.gather(1, top[..., None].expand(m, w, e.next_robot.shape[-1])).reshape(m * w, -1)
        humans = e.next_humans[:, None].expand(m, w, n, f).reshape(m * w, n, f)
        sel_mask = mask[:, None].expand(m, w, n).reshape(m * w, n)
        if obstacles is not None:
            obstacles = tuple(t.repeat_interleave(w, dim=0) for t in obstacles)
        return robot, humans, sel_mask, e.values.gather(1, top).reshape(-1), obstacles

    def _value_d(
        self, robot: torch.Tensor, humans: torch.Tensor, mask: torch.Tensor, v1: torch.Tensor, d: int, width: int,
        expand=None, obstacles: NodeObstacles = None,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """V^d of M nodes given their V^1 (M,). Returns (V^d (M,), the predicted humans (M, d-1,
        N, 5) and actions (M, d-1) along each node's best continuation). ``expand``: the
        one-step look-ahead to use (default :meth:`expand`); obstacles: the nodes' edges."""
        expand = self.expand if expand is None else expand
        m, n = humans.shape[:2]
        if d == 1:
            return v1, humans.new_zeros((m, 0, n, humans.shape[-1])), torch.zeros((m, 0), dtype=torch.long)
        e = expand(robot, humans, mask, obstacles)
        if d == 2:  # the max over the top-w one-step scores is the max over all of them
            best, idx = e.score.max(dim=1)
            path_h, path_a = e.next_humans[:, None], idx[:, None]
        else:
            _, top = e.score.topk(width, dim=1)  # (M, w)
            c_robot, c_humans, c_mask, c_v1, c_obs = self._select(e, mask, top, obstacles)
            vd, ph, pa = self._value_d(c_robot, c_humans, c_mask, c_v1, d - 1, width, expand, c_obs)
            vd = vd.view(m, width)
            q = e.reward.gather(1, top) + self.gamma_step * self._bootstrap(vd, e.done.gather(1, top))
            best, j = q.max(dim=1)
            rows = torch.arange(m)
            idx = top[rows, j]
            path_h = torch.cat([e.next_humans[:, None], ph.view(m, width, *ph.shape[1:])[rows, j]], dim=1)
            path_a = torch.cat([idx[:, None], pa.view(m, width, -1)[rows, j]], dim=1)
        return v1 / d + (d - 1) / d * best, path_h, path_a

    def plan(
        self,
        robot: torch.Tensor,
        humans: torch.Tensor,
        mask: torch.Tensor,
        depth: int | None = None,
        width: int | None = None,
        reference: bool | None = None,
        obstacles: torch.Tensor | None = None,
        obstacle_mask: torch.Tensor | None = None,
    ) -> PlanResult:
        """Choose an action for each of B states: robot (B, 9), humans (B, N, 5), mask (B, N);
        in worlds with obstacles also their edges, obstacles (B, O, 4) and obstacle_mask (B, O).

        ``depth`` / ``width`` / ``reference`` override the planner's settings for this call.
        The lean path (``reference`` False) runs under ``torch.inference_mode``: its tensors
        cannot enter autograd (the planner never needs gradients)."""
        d, w = self._check(self.depth if depth is None else depth, self.width if width is None else width)
        reference = self.reference if reference is None else reference
        if not isinstance(reference, bool):
            raise TypeError(f"reference must be True or False, got {reference!r}")
        if (obstacles is None) != (obstacle_mask is None):
            raise ValueError("obstacles and obstacle_mask must be given together")
        node_obstacles = None
        if obstacles is not None:
            # edge slots that are padding in every observation change nothing (masked exactly): dropped once
            used = (obstacle_mask > 0.5).any(dim=0)
            node_obstacles = (obstacles[:, used].float(), obstacle_mask[:, used].float())
        if reference:
            return self._search(robot.float(), humans.float(), mask.float(), d, w, self.expand, node_obstacles)
        if robot.shape[0] == 1 and robot.device.type == "cpu":
            search = self._numpy_search()
            if search is not None and search.ready():
                arrays = [t.detach().float()[0].numpy() for t in (robot, humans, mask)]
                if node_obstacles is not None:
                    arrays += [t.detach()[0].numpy() for t in node_obstacles]
                action, score, planned, path_a, path_h, calls = self._plan_numpy(search, *arrays[:3], d, w,
                                                                                 *arrays[3:])
                return PlanResult(
                    torch.tensor([action]), torch.from_numpy(score[None].copy()),
                    torch.from_numpy(planned[None].copy()), torch.from_numpy(np.asarray(path_a, dtype=np.int64)[None]),
                    torch.from_numpy(path_h[None].copy()), calls,
                )
        with torch.inference_mode():
            return self._search(robot.float(), humans.float(), mask.float(), d, w, self._expand_lean, node_obstacles)

    def _search(self, robot: torch.Tensor, humans: torch.Tensor, mask: torch.Tensor, d: int, w: int,
                expand, obstacles: NodeObstacles = None) -> PlanResult:
        self._calls = 0
        b = robot.shape[0]
        e = expand(robot, humans, mask, obstacles)
        if d == 1:
            action = e.score.argmax(dim=1)
            planned = e.score
            path_h, path_a = e.next_humans[:, None], action[:, None]
        else:
            _, top = e.score.topk(w, dim=1)  # (B, w)
            c_robot, c_humans, c_mask, c_v1, c_obs = self._select(e, mask, top, obstacles)
            vd, ph, pa = self._value_d(c_robot, c_humans, c_mask, c_v1, d, w, expand, c_obs)
            vd = vd.view(b, w)
            q = e.reward.gather(1, top) + self.gamma_step * self._bootstrap(vd, e.done.gather(1, top))
            j = q.argmax(dim=1)
            rows = torch.arange(b)
            action = top[rows, j]
            planned = torch.full_like(e.score, float("nan")).scatter(1, top, q)
            path_h = torch.cat([e.next_humans[:, None], ph.view(b, w, *ph.shape[1:])[rows, j]], dim=1)
            path_a = torch.cat([action[:, None], pa.view(b, w, -1)[rows, j]], dim=1)
        return PlanResult(action, e.score, planned, path_a, path_h, self._calls)
