"""Algorithm 1 of the paper: imitation learning from ORCA, then deep V-learning with planning.

:class:`Trainer` is the SB3-style algorithm object: ``Trainer(config, out_dir).learn()``,
``save(path)`` (the policy, in the agent's safetensors format), ``Trainer.load(run_dir)``
(resume), ``predict(observation)``. It composes the parts of a run, one module each:

- :mod:`.run_folder`: the run folder (``config.json``, the CSV logs, ``last.pt``, the policy files);
- :mod:`.imitation`: the ORCA demonstrations and the IL epochs;
- :mod:`.reinforcement`: the RL rounds (exploration, collection, updates, target copies);
- :mod:`.validation`: validation and the best checkpoint;
- :mod:`.updates`: the optimiser, the target network and the minibatch steps;
- :mod:`.records`: the typed counters, timing and log rows; :mod:`.seeding`: the random streams.

A run folder holds ``config.json`` (the :class:`~rgl_agent.training.config.TrainConfig`),
``last.pt`` (the resumable checkpoint: weights, target network, optimiser, replay memory,
counters; written atomically, read with ``torch.load(weights_only=True)``),
``best.safetensors`` (the policy with the best validation average return so far),
``final.safetensors`` (the policy at the end), ``episodes.csv`` (one row per episode, both
phases), ``il.csv`` (one row per IL epoch), ``val.csv`` (one row per validation), ``timing.json``.

With ``async_collection`` (the default) RL episodes are collected by a worker process started
with the ``spawn`` method (:mod:`rgl_agent.training.collector`): a script that calls
:meth:`Trainer.learn` must guard its entry point with ``if __name__ == "__main__":``, as for any
Python multiprocessing (the ``crowdnav-train`` command and notebooks need nothing).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from ..nets import init_relational_graphs
from ..policies import PlanningPolicy, make_policy
from .config import TrainConfig
from .imitation import Imitation
from .memory import ReplayMemory
from .records import Timing, TrainState
from .reinforcement import Reinforcement
from .run_folder import EPISODE_FIELDS, IL_FIELDS, VAL_FIELDS, RunFolder, RunFolderError
from .seeding import (
    PHASE_BATCH,
    PHASE_EXPLORE,
    PHASE_IL,
    PHASE_INIT,
    PHASE_RL,
    PHASE_SHUFFLE,
    derive_seed,
    episode_seed,
)
from .updates import Updater, flush_denormals
from .validation import Validation
from .worlds import training_envs

__all__ = ["EPISODE_FIELDS", "IL_FIELDS", "PHASE_BATCH", "PHASE_EXPLORE", "PHASE_IL", "PHASE_INIT", "PHASE_RL",
           "PHASE_SHUFFLE", "VAL_FIELDS", "RunFolderError", "Trainer", "derive_seed", "episode_seed", "flush_denormals"]


def _make_policy(cfg: TrainConfig, env) -> tuple[PlanningPolicy, dict[str, Any]]:
    """The policy to train and its ``make_policy`` keyword arguments (for the collection worker).
    Graph schemes other than xavier (the policies' own draw) re-draw W_a and W(l) from the run seed."""
    kwargs: dict[str, Any] = {"config": cfg.env, "seed": cfg.seed, "mask_terminal": cfg.mask_terminal}
    if cfg.planning_depth is not None:
        kwargs["depth"] = cfg.planning_depth
    if cfg.planning_width is not None:
        kwargs["width"] = cfg.planning_width
    for frame in ("value_frame", "motion_frame"):
        if getattr(cfg, frame) != "world":
            kwargs[frame] = getattr(cfg, frame)
    if cfg.obstacle_nodes:  # left out otherwise: the paper's networks, as before the option existed
        kwargs.update(obstacle_nodes=True, obstacle_range=cfg.obstacle_range)
    policy: PlanningPolicy = make_policy(cfg.method, env.observation_space, env.action_space, **kwargs)  # type: ignore[assignment]
    if cfg.graph_init != "xavier":
        g = torch.Generator().manual_seed(derive_seed(cfg.seed, PHASE_INIT, 0))
        for net in (policy.value_net, policy.motion_net):
            if net is not None:
                init_relational_graphs(net, cfg.graph_init, g)
    return policy, {k: v for k, v in kwargs.items() if k != "config"}


class Trainer:
    """Train one method (``config.method``) with Algorithm 1; see the module docstring.

    out_dir: run folder (None: nothing is written, no resume). If it holds a run with the same
    settings, :meth:`learn` resumes from its last checkpoint; a run with other settings raises
    :class:`RunFolderError` unless ``overwrite`` (which deletes the folder's contents).
    ``rl_episodes`` alone may differ (a resumed run can be extended). progress: tqdm bars.
    """

    def __init__(self, config: TrainConfig, out_dir: str | Path | None = None, overwrite: bool = False,
                 progress: bool = True) -> None:
        self.config, self.progress = config, progress
        torch.set_num_threads(config.torch_threads)
        self.env_config = config.env
        self.envs = training_envs(config, config.num_envs, "discrete")
        self.slots = int(self.envs[0].observation_space["humans"].shape[0])
        self.policy, policy_kwargs = _make_policy(config, self.envs[0])
        self.value_net, self.motion_net = self.policy.value_net, self.policy.motion_net
        space = self.envs[0].observation_space
        obstacle_slots = int(space["obstacles"].shape[0]) if "obstacles" in space.spaces else 0
        self.memory = ReplayMemory(config.memory_capacity, self.slots, obstacle_slots)
        self.updater = Updater(self.policy, self.memory, config)
        self.gamma = config.env.gamma_step
        self.state, self.timing = TrainState(), Timing()
        self.stopped_early = False
        self.out = None if out_dir is None else Path(out_dir)
        self.folder = None if self.out is None else RunFolder(self.out, config, overwrite)
        folder = self.folder
        self.imitation = Imitation(config, self.memory, self.updater,
                                   None if folder is None else (folder.episodes, folder.il),
                                   self._bar, self._checkpoint)
        self.validation = Validation(config, self.policy, folder)
        self.reinforcement = Reinforcement(config, self.policy, self.envs, self.memory, self.updater, policy_kwargs,
                                           None if folder is None else folder.episodes, self._bar, self.validation,
                                           self._checkpoint)
        if folder is not None:
            ck = folder.load_checkpoint()
            if ck is not None:
                self._restore(ck)
            folder.truncate_logs(None if ck is None else self.state)

    # ------------------------------------------------------------------ the parts' state
    @property
    def target_net(self) -> torch.nn.Module:
        return self.updater.target_net

    @property
    def fused(self):
        """The hand-written update (:class:`~rgl_agent.training.fused.FusedGraphs` or
        :class:`~rgl_agent.training.sarl_grad.SARLGradients`), or None (autograd)."""
        return self.updater.fused

    @property
    def optimizer(self) -> torch.optim.Optimizer:
        return self.updater.optimizer

    @property
    def last_validation(self) -> dict[str, Any] | None:
        """The summary of the latest validation (None before the first)."""
        return self.validation.last

    def _train_on(self, idx: torch.Tensor, target_fn: Callable[[torch.Tensor], torch.Tensor]):
        """:meth:`Updater.train_on <rgl_agent.training.updates.Updater.train_on>` (the update benchmarks call it)."""
        return self.updater.train_on(idx, target_fn)

    # ------------------------------------------------------------------ checkpoint
    def _checkpoint(self) -> None:
        if self.folder is None:
            return
        payload = {
            "format": "rgl_agent.training.checkpoint", "version": 1,
            "state": self.state.to_dict(),
            "timing": self.timing.to_dict(),
            "policy": self.policy.state_dict(),
            "target": self.target_net.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "memory": self.memory.state_dict(),
        }
        if self.reinforcement.acting is not None:
            payload["acting"] = self.reinforcement.acting
        self.folder.save_checkpoint(payload, self.timing_report())

    def _restore(self, ck: dict[str, Any]) -> None:
        self.state = TrainState.from_dict(ck["state"])
        self.timing = Timing.from_dict(ck["timing"])
        self.policy.load_state_dict(ck["policy"])
        self.target_net.load_state_dict(ck["target"])
        self.optimizer.load_state_dict(ck["optimizer"])
        self.memory.load_state_dict(ck["memory"])
        self.reinforcement.acting = ck.get("acting")  # absent: the next round acts with the restored weights

    # ------------------------------------------------------------------ SB3-style API
    def learn(self, progress_bar: bool | None = None, stop_after_s: float | None = None) -> Trainer:
        """Run (or resume) the whole schedule: IL demonstrations, IL epochs, RL episodes.

        stop_after_s: wall-clock budget in s; once spent, RL stops after the current round with
        a checkpoint (the run stays resumable and not "done"; ``self.stopped_early`` is set).
        Runs with denormal floats flushed to zero (:func:`flush_denormals`)."""
        if progress_bar is not None:
            self.progress = progress_bar
        deadline = None if stop_after_s is None else time.perf_counter() + stop_after_s
        self.stopped_early = False
        with flush_denormals():
            self._run_schedule(deadline)
        return self

    def _run_schedule(self, deadline: float | None) -> None:
        st = self.state
        if st.stage == "start":
            self.imitation.collect(st, self.timing)
            st.stage = "il_collected"
            self._checkpoint()
        if st.stage == "il_collected":
            self.imitation.train(st, self.timing)
            self.updater.set_lr(self.config.rl_lr)
            self.updater.sync_target()
            st.stage = "rl"
            self.validation(st, self.timing)
            self._checkpoint()
        if st.stage in ("rl", "done"):
            self.stopped_early = self.reinforcement.run(st, self.timing, deadline)
            if self.stopped_early:
                return
            st.stage = "done"
            self._checkpoint()
            if self.folder is not None:
                self.folder.save_final(self.policy)

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """The policy's SB3 ``predict`` (greedy planning)."""
        return self.policy.predict(observation, state, episode_start, deterministic)

    def save(self, path: str | Path) -> None:
        """Write the current policy (agent safetensors format, loadable by ``load_policy``)."""
        self.policy.save(path)

    @classmethod
    def load(cls, run_dir: str | Path, progress: bool = True, **changes: Any) -> Trainer:
        """The trainer of an existing run folder, at its last checkpoint (``learn()`` resumes).
        ``changes`` may extend ``rl_episodes``."""
        config = TrainConfig.load(Path(run_dir) / "config.json")
        if changes:
            config = config.replace(**changes)
        return cls(config, run_dir, progress=progress)

    # ------------------------------------------------------------------ helpers
    def _bar(self, total: int, desc: str, initial: int = 0):
        from tqdm.auto import tqdm

        return tqdm(total=total, desc=desc, initial=initial, disable=not self.progress, dynamic_ncols=True, leave=False)

    def timing_report(self) -> dict[str, Any]:
        """The timing totals plus rates (see :meth:`~rgl_agent.training.records.Timing.report`)."""
        return self.timing.report()
