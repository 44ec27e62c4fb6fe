"""The networks' updates: the optimiser, the target network, minibatch steps on the replay memory.

One Adam optimiser covers the value network f_V and (MP-RGL) the motion network f_P; a step
minimises the value loss (MSE to the targets) plus ``motion_loss_weight`` times the motion loss
(masked MSE of the predicted next human states). With ``fused_update`` the losses and gradients
come from :class:`~rgl_agent.training.fused.FusedGraphs` (MP-RGL, RGL-Linear) or
:class:`~rgl_agent.training.sarl_grad.SARLGradients` (LM-SARL), without an autograd graph;
otherwise from autograd on the eager networks. A value network with obstacle nodes reads the
minibatch's obstacle edges from the memory on either path (:class:`~rgl_agent.training.fused.FusedGraphs`
adds them to the value graph; ``compile_update`` covers them too, :mod:`.compiled_update`). With
``bucket_update`` a minibatch of states padded beyond what they use (a mix of worlds) is computed in
shape buckets (:mod:`.buckets`):
:meth:`Updater.step` adds the buckets' shares of the losses and gradients. The target network V_target is a
frozen copy of f_V; the replay memory caches V_target(s') per transition (see
:meth:`Updater.sync_target`).
"""

from __future__ import annotations

import contextlib
import copy
from collections.abc import Callable

import torch

from ..nets import MPRGLValueNetwork
from ..policies import PlanningPolicy
from .buckets import BucketCost, BucketPlan, bucketed_loss_and_grad, plan_buckets, slots_in_use
from .compiled_update import MAX_COMPILED_BUCKET_SHAPES, CompiledUpdate
from .config import TrainConfig
from .fused import OBSTACLE_SLOT_STEP, FusedGraphs, can_fuse
from .memory import ReplayMemory, td_targets
from .sarl_grad import SARLGradients, can_hand_differentiate
from .shared_step_adam import SharedStepAdam, shared_step_adam_supported

__all__ = ["MAX_COMPILED_BUCKET_SHAPES", "Updater", "flush_denormals"]

Losses = tuple[list[torch.Tensor], list[torch.Tensor]]


@contextlib.contextmanager
def flush_denormals():
    """Flush denormal floats to zero inside (torch's process-wide setting; off again after).

    Adam's moment estimates of parameters whose gradient stays 0 (e.g. the weights of a ReLU
    unit that never fires) decay geometrically into the denormal range, where x86 arithmetic is
    tens of times slower: in a full MP-RGL run a third of Adam's state was denormal and an
    update took 7.8 ms instead of 2.5 ms. Values below 1.2e-38 change nothing in training."""
    supported = torch.set_flush_denormal(True)
    try:
        yield supported
    finally:
        torch.set_flush_denormal(False)


def _adam(params, lr: float) -> torch.optim.Adam:
    """Adam with the fused CPU kernel where this torch has it (one kernel for all parameters:
    ~1 ms less per update than the per-parameter loop at these sizes), called with one shared
    step counter (:class:`~.shared_step_adam.SharedStepAdam`: bit for bit torch's fused Adam,
    without its per-parameter Python work per step)."""
    if shared_step_adam_supported():
        return SharedStepAdam(params, lr=lr)
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except (RuntimeError, TypeError, ValueError):
        return torch.optim.Adam(params, lr=lr)


class Updater:
    """Updates of ``policy``'s networks on minibatches of ``memory`` rows (see the module docstring).

    The optimiser starts with ``config.il_lr``; :meth:`set_lr` switches it for RL."""

    def __init__(self, policy: PlanningPolicy, memory: ReplayMemory, config: TrainConfig) -> None:
        self.value_net, self.motion_net = policy.value_net, policy.motion_net
        self.memory = memory
        self.gamma = config.env.gamma_step
        self.motion_loss_weight = config.motion_loss_weight
        self.target_net = copy.deepcopy(self.value_net).requires_grad_(False)
        self.fused: FusedGraphs | SARLGradients | None = None
        if config.fused_update and can_fuse(self.value_net, self.motion_net):
            self.fused = FusedGraphs(self.value_net, self.motion_net)
        elif config.fused_update and can_hand_differentiate(self.value_net, self.motion_net):
            self.fused = SARLGradients(self.value_net)
        #: the compiled hand-written update (``compile_update``): padded minibatches of ``batch_size``
        #: only, and the shape buckets (one compiled function per shape, :mod:`.compiled_update`)
        self._compiled: CompiledUpdate | None = None
        self._compiled_batch = config.batch_size
        if config.compile_update and self.fused is not None:
            self._compiled = CompiledUpdate(self.fused.loss_and_grad, MAX_COMPILED_BUCKET_SHAPES)
        #: shape buckets (``bucket_update``): MP-RGL's and RGL-Linear's hand-written update only
        self._bucketed = config.bucket_update and isinstance(self.fused, FusedGraphs)
        #: the cost model that chooses a minibatch's buckets (:func:`~.buckets.plan_buckets`)
        self.bucket_cost = BucketCost()
        if self.fused is not None:
            params = self.fused.optimizer_params()
            self._fused_params = params
        else:
            params = list(self.value_net.parameters())
            if self.motion_net is not None:
                params += list(self.motion_net.parameters())
        self.optimizer = _adam(params, config.il_lr)
        self._zero = torch.zeros(())

    def set_lr(self, lr: float) -> None:
        for g in self.optimizer.param_groups:
            g["lr"] = lr

    # ------------------------------------------------------------------ values and targets
    @staticmethod
    def value(net: torch.nn.Module, robot, humans, mask, obstacles=None, obstacle_mask=None) -> torch.Tensor:
        """V of plain states robot (B, 9), humans (B, N, 5), mask (B, N) -> (B,); obstacles (B, O, 4),
        obstacle_mask (B, O) go to a value network with obstacle nodes (ignored otherwise)."""
        if getattr(net, "obstacle_nodes", False):
            return net(robot[:, None], humans, mask, obstacles, obstacle_mask)[:, 0]
        if isinstance(net, MPRGLValueNetwork):
            # one robot state per graph: the plain relational graph (robot row only) is the same
            # function as the planner's shared-human path and cheaper to differentiate
            return net.head(net.graph(robot, humans, mask, robot_row_only=True)[0][..., 0, :])[..., 0]
        return net(robot[:, None], humans, mask)[:, 0]

    def _target_value(self, robot, humans, mask, obstacles=None, obstacle_mask=None) -> torch.Tensor:
        return self.value(self.target_net, robot, humans, mask, obstacles, obstacle_mask)

    def refresh_next_values(self, indices: torch.Tensor | None = None) -> None:
        """Recompute the memory's cached V_target(s') of ``indices`` (all rows by default)."""
        self.memory.refresh_next_values(self._target_value, indices)

    def sync_target(self) -> None:
        """Copy f_V into the target network and refresh every cached V_target(s')."""
        self.target_net.load_state_dict(self.value_net.state_dict())
        self.refresh_next_values()

    def td_targets(self, idx: torch.Tensor) -> torch.Tensor:
        """r + gamma V_target(s') of memory rows ``idx`` (any shape), the bootstrap masked at terminals."""
        m = self.memory
        return td_targets(m.reward[idx], m.next_value[idx], m.done[idx], self.gamma)

    # ------------------------------------------------------------------ steps
    def step(self, robot, humans, mask, target, next_humans, obstacles=None) -> tuple[torch.Tensor, torch.Tensor]:
        """One Adam step on the value loss plus (MP-RGL) the motion loss; returns both losses
        (detached). Both networks' parameters are disjoint, so one optimiser over the sum
        equals two separate updates. obstacles: (edges (B, O, 4), mask (B, O)) of the states, or
        None (read by a value network with obstacle nodes only)."""
        if self.fused is not None:  # MP-RGL, RGL-Linear, LM-SARL: the losses and their gradients by hand
            args = (robot, humans, mask, target, next_humans, self.motion_loss_weight)
            if getattr(self.fused, "f_o", None) is not None:  # a value graph with obstacle nodes
                # gathered outside the compiled function: their count varies between minibatches
                args += (self.fused.obstacle_nodes(robot, *(obstacles or (None, None))),)
            plan = self._bucket_plan(mask, args[6] if len(args) > 6 else None) if self._bucketed else None
            if plan is not None:
                loss_v, loss_m = bucketed_loss_and_grad(self._bucket_call, self._fused_params, plan, *args)
            elif self._uses_compiled(robot):
                assert self._compiled is not None
                loss_v, loss_m = self._compiled.padded(*args)
            else:
                loss_v, loss_m = self.fused.loss_and_grad(*args)
            self.optimizer.step()
            return loss_v, loss_m
        v = self.value(self.value_net, robot, humans, mask, *(obstacles or (None, None)))
        loss_v = torch.nn.functional.mse_loss(v, target)
        loss = loss_v
        if self.motion_net is not None:
            # prediction and true next humans in the frame the motion network predicts in
            pred, true_next = self.motion_net.prediction_and_target(robot, humans, mask, next_humans)
            w = mask[..., None]
            loss_m = (((pred - true_next) ** 2) * w).sum() / (w.sum() * pred.shape[-1]).clamp(min=1.0)
            loss = loss + self.motion_loss_weight * loss_m
        else:
            loss_m = self._zero
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        return loss_v.detach(), loss_m.detach()

    def _bucket_plan(self, mask: torch.Tensor, obstacle_nodes: tuple[torch.Tensor, torch.Tensor] | None
                     ) -> BucketPlan | None:
        """The shape buckets of a minibatch with human mask (B, N) and the value graph's obstacle nodes
        (:meth:`~.fused.FusedGraphs.obstacle_nodes`, or None), or None where one bucket would be the
        whole padded minibatch (every minibatch of a single world): then the padded update runs as is."""
        edges = 0 if obstacle_nodes is None else obstacle_nodes[1].shape[1]
        edges_used = (torch.zeros(mask.shape[0], dtype=torch.long) if obstacle_nodes is None
                      else slots_in_use(obstacle_nodes[1]))
        plan = plan_buckets(slots_in_use(mask), edges_used, mask.shape[1], edges, OBSTACLE_SLOT_STEP, self.bucket_cost)
        whole = len(plan.buckets) == 1 and (plan.buckets[0].humans, plan.buckets[0].edges) == (mask.shape[1], edges)
        return None if whole else plan

    def _bucket_call(self, *args) -> tuple[torch.Tensor, torch.Tensor]:
        """One bucket's :meth:`~.fused.FusedGraphs.loss_and_grad` (its arguments), under ``compile_update``
        compiled for the bucket's (humans, edges) shape with its batch dim dynamic
        (:meth:`~.compiled_update.CompiledUpdate.bucket`: which buckets run eagerly and why)."""
        assert self.fused is not None
        return self.fused.loss_and_grad(*args) if self._compiled is None else self._compiled.bucket(*args)

    def _uses_compiled(self, robot: torch.Tensor) -> bool:
        # one compiled shape: other batch sizes (the last IL minibatch) would each compile again
        return self._compiled is not None and robot.shape[0] == self._compiled_batch

    def train_on(self, idx: torch.Tensor, target_fn: Callable[[torch.Tensor], torch.Tensor]) -> Losses:
        """Updates on the minibatches idx (U, B) of memory rows: every tensor of all U minibatches
        is gathered in one indexing op per field (no per-sample Python work), ``target_fn(idx)``
        gives their value targets (U, B) at once (the target network is fixed meanwhile)."""
        m = self.memory
        robot, humans, mask = m.robot[idx], m.humans[idx], m.mask[idx]
        nxt = m.next_humans[idx] if self.motion_net is not None else [None] * len(idx)
        obstacles = self._obstacles(idx)
        target = target_fn(idx)
        lv, lm = [], []
        for u in range(len(idx)):
            a, b = self.step(robot[u], humans[u], mask[u], target[u], nxt[u],
                             None if obstacles is None else (obstacles[0][u], obstacles[1][u]))
            lv.append(a)
            lm.append(b)
        return lv, lm

    def update(self, idx: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """One update on memory rows ``idx`` (B,) towards ``target`` (B,)."""
        m = self.memory
        return self.step(m.robot[idx], m.humans[idx], m.mask[idx], target,
                         m.next_humans[idx] if self.motion_net is not None else None, self._obstacles(idx))

    def _obstacles(self, idx: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor] | None:
        """The obstacle edges of memory rows ``idx`` where the value network reads them, else None."""
        return self.memory.obstacles_of(idx) if getattr(self.value_net, "obstacle_nodes", False) else None
