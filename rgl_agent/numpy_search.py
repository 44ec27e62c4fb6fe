"""The planner's d-step search for one observation, in NumPy float32 (MP-RGL, RGL-Linear).

The same search as :class:`rgl_agent.planner.Planner` (see its module docstring for the
equations), laid out for one observation, where every tensor op would cost more than its
arithmetic:

- padded human slots are dropped once (they change no value, no prediction of a real human and
  no reward), so the kernels of :mod:`rgl_agent.lean_numpy` never mask;
- the w children of a search node share the node's predicted humans, so their own predictions
  (f_P from each child's robot state) are one kernel call over (parent, w children) that embeds
  those humans once;
- the rewards' closest-approach geometry is laid out (M, N, K) so that the min over the humans
  runs over a leading axis;
- in worlds with obstacles, the observation's real edges are shared by every node of its tree
  (the obstacle gaps of :mod:`rgl_agent.obstacle_reward`, as in the planner's other paths, and
  the obstacle nodes of a value network that has them).

It makes the same network calls as the planner's other paths (one motion call and the chunked
value calls per level), so ``forward_calls`` is the same number.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from crowdnav_env.geometry import min_center_distance
from crowdnav_env.reward import RewardFunction

from .lean_numpy import NumpyKernel, NumpyMotion
from .models import RobotKinematics
from .obstacle_reward import contact_gaps, reward_distance

__all__ = ["NumpyExpansion", "NumpySearch"]


@dataclass
class NumpyExpansion:
    """One-step look-ahead of M nodes over K actions (NumPy; see :class:`rgl_agent.planner.Expansion`).

    reward, values, score (M, K) float32; done (M, K) bool; next_robot (M, K, 9)."""

    reward: np.ndarray
    done: np.ndarray
    values: np.ndarray
    score: np.ndarray
    next_robot: np.ndarray


class NumpySearch:
    """d-step search of one observation with NumPy kernels of the value and motion networks.

    value: the value kernel; motion: f_P's kernel, or None for the linear human model (p' = p +
    v dt, v' = v: :class:`~rgl_agent.models.LinearModel`). Their parameters are read at each
    :meth:`ready`. kinematics, reward_fn, actions (K, 2), gamma_step, mask_terminal,
    chunk_graphs: as the owning :class:`~rgl_agent.planner.Planner`'s."""

    def __init__(self, value: NumpyKernel, motion: NumpyMotion | None, kinematics: RobotKinematics,
                 reward_fn: RewardFunction, actions: np.ndarray, gamma_step: float, mask_terminal: bool,
                 chunk_graphs: int) -> None:
        self.value, self.motion = value, motion
        self.kinematics = kinematics
        self.reward_fn = reward_fn
        self.actions = np.ascontiguousarray(actions, dtype=np.float32)
        self.gamma_step = float(gamma_step)
        self.mask_terminal = mask_terminal
        self.chunk_graphs = int(chunk_graphs)
        self.calls = 0
        self._table: tuple | None = None  # (v_pref, velocities, their displacements, velocities component first)
        self._edges: np.ndarray | None = None  # (1, O_real, 4): the real obstacle edges of the observation planned

    # ------------------------------------------------------------------ one step
    def _values(self, robot: np.ndarray, humans: np.ndarray) -> np.ndarray:
        """V of robot (M, K, 9) sharing humans (M, N, 5) per node, chunked by node as the planner; a
        value network with obstacle nodes also reads the observation's real edges."""
        m, k = robot.shape[:2]
        edges = None
        if self._edges is not None and self.value.obstacle_nodes:
            edges = np.asarray(self._edges[0], dtype=np.float32)
        step = max(1, self.chunk_graphs // max(k, 1))
        if m <= step:
            self.calls += 1
            return self.value(robot, humans, edges)
        parts = []
        for i in range(0, m, step):
            self.calls += 1
            parts.append(self.value(robot[i : i + step], humans[i : i + step], edges))
        return np.concatenate(parts, axis=0)

    def _predict(self, robot: np.ndarray, humans: np.ndarray) -> np.ndarray:
        """Next humans (M, K, N, 5) of K robot states per node sharing the node's humans (M, N, 5)."""
        if self.motion is None:
            nxt = self._linear(humans)
            return np.broadcast_to(nxt[:, None], (robot.shape[0], robot.shape[1], *nxt.shape[1:]))
        self.calls += 1
        return self.motion(robot, humans)

    def _linear(self, humans: np.ndarray) -> np.ndarray:
        """The linear model's next humans (..., N, 5), the same operations as LinearModel's."""
        out = humans.copy()
        out[..., 0:2] += humans[..., 2:4] * self.kinematics.time_step
        return out

    def step_robot(self, robot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Successors of M robot states (M, 9) for every action: (next robot (M, K, 9), the
        velocities component first (2, M or 1, K)).

        Holonomic velocities depend on the action and v_pref only, so they are computed once per
        v_pref (by :meth:`~rgl_agent.models.RobotKinematics.step_numpy`, whose position update
        p + v dt this repeats with the same operations)."""
        if self.kinematics.kinematics != "holonomic":
            next_robot, vel = self.kinematics.step_numpy(robot, self.actions)
            return next_robot, vel.transpose(2, 0, 1)
        v_pref = float(robot[0, 7])
        if self._table is None or self._table[0] != v_pref:
            _, vel = self.kinematics.step_numpy(robot[:1], self.actions)  # (1, K, 2)
            self._table = (v_pref, vel, vel * self.kinematics.time_step, np.ascontiguousarray(vel.transpose(2, 0, 1)))
        _, vel, step, vel_t = self._table
        out = np.empty((robot.shape[0], vel.shape[1], robot.shape[1]), dtype=np.float32)
        np.add(robot[:, None, 0:2], step, out=out[..., 0:2])
        out[..., 2:4] = vel
        out[..., 4:] = robot[:, None, 4:]  # radius, goal, v_pref, heading
        return out, vel_t

    def rewards(self, robot: np.ndarray, humans: np.ndarray, next_humans: np.ndarray, next_robot: np.ndarray,
                vel_t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """R_hat (M, K) float32 and the predicted terminal flags (M, K) of M nodes: robot (M, 9),
        humans (M, N, 5) at the node, next_humans (M, N, 5), next_robot (M, K, 9), vel_t the
        robot's velocities (2, M or 1, K).

        The closest approach of the robot and each human is
        :func:`crowdnav_env.geometry.min_center_distance` on relative positions and velocities
        held component first ((2, M, N, K) memory, passed as (M, N, K, 2) views), so each of its
        steps runs on contiguous (M, N, K) arrays."""
        dt = self.kinematics.time_step
        if humans.shape[1]:
            rel_pos = humans[..., 0:2].transpose(2, 0, 1)[..., None] - robot[:, 0:2].T[:, :, None, None]  # (2, M, N, 1)
            rel_vel = next_humans[..., 2:4].transpose(2, 0, 1)[..., None] - vel_t[:, :, None, :]  # (2, M, N, K)
            d = min_center_distance(rel_pos.transpose(1, 2, 3, 0), rel_vel.transpose(1, 2, 3, 0), dt)  # (M, N, K)
            d -= robot[:, None, 4:5]
            d -= humans[:, :, 4:5]
            min_dist = d.min(axis=1)
        else:
            min_dist = np.full(next_robot.shape[:2], np.inf, dtype=np.float32)
        if self._edges is not None:
            gaps = contact_gaps(robot[:, 0:2], next_robot[..., 0:2], robot[:, 4], self._edges, None)
            min_dist = reward_distance(min_dist, gaps)
        gap = next_robot[..., 0:2] - robot[:, None, 5:7]  # the end position p + v dt minus the goal
        reached = np.sqrt(gap[..., 0] ** 2 + gap[..., 1] ** 2) < robot[:, None, 4]
        reward = np.asarray(self.reward_fn(min_dist, reached), dtype=np.float32)
        return reward, (min_dist < 0.0) | reached

    def expand(self, robot: np.ndarray, humans: np.ndarray, next_humans: np.ndarray) -> NumpyExpansion:
        """One-step look-ahead of M nodes, robot (M, 9), humans (M, N, 5), given their predicted
        humans (M, N, 5)."""
        next_robot, vel_t = self.step_robot(robot)
        reward, done = self.rewards(robot, humans, next_humans, next_robot, vel_t)
        values = self._values(next_robot, next_humans)
        score = reward + self.gamma_step * self._bootstrap(values, done)
        return NumpyExpansion(reward, done, values, score, next_robot)

    def _bootstrap(self, values: np.ndarray, done: np.ndarray) -> np.ndarray:
        return np.where(done, np.float32(0.0), values) if self.mask_terminal else values

    @staticmethod
    def _top(score: np.ndarray, w: int) -> np.ndarray:
        """Indices (M, w) of the w best scores per row, best first."""
        return np.argsort(-score, axis=1, kind="stable")[:, :w]

    # ------------------------------------------------------------------ search
    def _value_d(self, e: NumpyExpansion, next_humans: np.ndarray, top: np.ndarray, d: int, w: int):
        """V^d of the children ``top`` (M, w) of M expanded nodes whose predicted humans are
        ``next_humans`` (M, N, 5). Returns V^d (M * w,), the predicted humans (M * w, d - 1, N, 5)
        and the actions (M * w, d - 1) along each child's best continuation."""
        m = top.shape[0]
        rows = np.arange(m)[:, None]
        c_robot = e.next_robot[rows, top]  # (M, w, 9)
        v1 = e.values[rows, top].reshape(-1)  # (M * w,)
        n = next_humans.shape[1]
        c_next = self._predict(c_robot, next_humans).reshape(m * w, n, next_humans.shape[2])  # children's next humans
        c_humans = np.repeat(next_humans, w, axis=0)  # (M * w, N, 5): the humans at each child
        c = self.expand(c_robot.reshape(m * w, -1), c_humans, c_next)
        if d == 2:  # the max over the top-w one-step scores is the max over all of them
            idx = c.score.argmax(axis=1)
            return v1 / d + (d - 1) / d * c.score.max(axis=1), c_next[:, None], idx[:, None]
        c_top = self._top(c.score, w)  # (M * w, w)
        vd, ph, pa = self._value_d(c, c_next, c_top, d - 1, w)
        vd = vd.reshape(m * w, w)
        crow = np.arange(m * w)[:, None]
        q = c.reward[crow, c_top] + self.gamma_step * self._bootstrap(vd, c.done[crow, c_top])
        j = q.argmax(axis=1)
        cr = np.arange(m * w)
        best = q[cr, j]
        path_h = np.concatenate([c_next[:, None], ph.reshape(m * w, w, *ph.shape[1:])[cr, j]], axis=1)
        path_a = np.concatenate([c_top[cr, j][:, None], pa.reshape(m * w, w, -1)[cr, j]], axis=1)
        return v1 / d + (d - 1) / d * best, path_h, path_a

    def ready(self) -> bool:
        """Whether both kernels can run on their modules' current parameters (rebinding the
        parameter views if their storage moved); call before :meth:`plan`."""
        return self.value.refresh() & (self.motion is None or self.motion.refresh())

    def plan(self, robot: np.ndarray, humans: np.ndarray, mask: np.ndarray, d: int, w: int,
             obstacles: np.ndarray | None = None, obstacle_mask: np.ndarray | None = None):
        """Search one observation: robot (9,), humans (N, 5), mask (N,) float32; in worlds with
        obstacles its edges obstacles (O, 4) and obstacle_mask (O,) (padding rows are dropped).

        Returns (action, action_values (K,), planned_values (K,), plan_actions (d,),
        predicted_humans (d, N, 5), forward calls): the fields of
        :class:`~rgl_agent.planner.PlanResult` without the batch axis. Padded slots of
        ``predicted_humans`` keep their observed rows, as f_P returns them."""
        self.calls = 0
        if (obstacles is None) != (obstacle_mask is None):
            raise ValueError("obstacles and obstacle_mask must be given together")
        self._edges = None if obstacles is None else np.asarray(obstacles)[np.asarray(obstacle_mask) > 0.5][None]
        real = mask > 0.5
        all_real = bool(real.all())
        h = (humans if all_real else humans[real])[None]  # (1, N_real, 5)
        r = robot[None]  # (1, 9)
        nh = self._predict(r[:, None, :], h)[:, 0]  # (1, N_real, 5)
        e = self.expand(r, h, nh)
        score = e.score[0]
        if d == 1:
            action = int(score.argmax())
            planned = score
            path_h, path_a = nh, np.array([action])
        else:
            top = self._top(e.score, w)  # (1, w)
            vd, ph, pa = self._value_d(e, nh, top, d, w)
            q = e.reward[0, top[0]] + self.gamma_step * self._bootstrap(vd, e.done[0, top[0]])
            j = int(q.argmax())
            action = int(top[0, j])
            planned = np.full(score.shape, np.nan, dtype=np.float32)
            planned[top[0]] = q
            path_h = np.concatenate([nh, ph[j]], axis=0)  # (d, N_real, 5)
            path_a = np.empty(d, dtype=np.int64)
            path_a[0] = action
            path_a[1:] = pa[j]
        if not all_real:  # padded slots: what the model does with them (f_P keeps them, linear moves them)
            full = np.empty((path_h.shape[0], *humans.shape), dtype=np.float32)
            slots = humans
            for step in range(path_h.shape[0]):
                if self.motion is None:
                    slots = self._linear(slots)
                full[step] = slots
            full[:, real] = path_h
            path_h = full
        return action, score, planned, path_a, path_h, self.calls

