"""Reinforcement learning, the second phase of training: deep V-learning with planning.

RL runs in rounds of ``num_envs`` episodes, each acting epsilon-greedily over the planner
(epsilon from the config's linear schedule, per episode). After a round its episodes go into the
replay memory, then ``train_batches`` minibatch updates per episode follow towards TD targets.
The target network is copied every ``target_update_interval`` RL episodes; validation runs
every ``val_interval`` and a resumable checkpoint is written every ``checkpoint_interval`` (and
after each validation). With ``async_collection`` the next round is collected by a worker
process during this round's updates, with the weights from before them (a one-round lag, fixed
by the schedule; see :mod:`rgl_agent.training.collector`).
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from ..policies import PlanningPolicy
from .collector import ProcessCollector, RoundSpec, collect_round
from .config import TrainConfig
from .episodes import episode_row, keeps, stored_transitions
from .memory import ReplayMemory
from .records import EpisodeRow, Timing, TrainState
from .rollout import Episode
from .run_folder import CSVLog
from .seeding import PHASE_BATCH, PHASE_EXPLORE, PHASE_RL, derive_seed, episode_seed
from .updates import Updater
from .validation import Validation

__all__ = ["Reinforcement"]


class Reinforcement:
    """The RL phase of one run (see the module docstring).

    policy / envs: the learner's policy and its in-process envs (inline collection).
    policy_kwargs: ``make_policy``'s keyword arguments, for the collection worker's copy.
    log: the episode log (None: not logged). bar: makes progress bars. validate / checkpoint: the
    run's validation and checkpoint writer. ``acting``: the weights the round in flight acts with
    (async collection; saved in the checkpoint so that a resumed run acts as the uninterrupted one)."""

    def __init__(self, config: TrainConfig, policy: PlanningPolicy, envs: list, memory: ReplayMemory, updater: Updater,
                 policy_kwargs: dict[str, Any], log: CSVLog | None, bar: Callable[..., Any], validate: Validation,
                 checkpoint: Callable[[], None]) -> None:
        self.config, self.policy, self.envs, self.memory, self.updater = config, policy, envs, memory, updater
        self.policy_kwargs, self.log, self.bar = policy_kwargs, log, bar
        self.validate, self.checkpoint = validate, checkpoint
        self.acting: dict[str, torch.Tensor] | None = None

    def round(self, done0: int) -> RoundSpec:
        """The round of RL episodes that starts at episode ``done0``."""
        cfg = self.config
        n = min(cfg.num_envs, cfg.rl_episodes - done0)
        return RoundSpec(done0, tuple(episode_seed(cfg.seed, PHASE_RL, done0 + i) for i in range(n)),
                         tuple(cfg.epsilon(done0 + i) for i in range(n)), (cfg.seed, PHASE_EXPLORE, done0))

    def _weights_snapshot(self) -> dict[str, torch.Tensor]:
        """A copy of the policy's weights (the optimiser changes them in place)."""
        return {k: v.detach().clone() for k, v in self.policy.state_dict().items()}

    def _collector(self):
        if not self.config.async_collection:
            return contextlib.nullcontext(None)
        return ProcessCollector(self.config.method, self.policy_kwargs, self.config.env.to_dict(), self.config.num_envs,
                                [[w, dict(s)] for w, s in self.config.worlds])

    def run(self, state: TrainState, timing: Timing, deadline: float | None) -> bool:
        """RL rounds from ``state.rl_episodes`` to ``rl_episodes``; returns True if it stopped
        early because ``time.perf_counter()`` passed ``deadline`` (with a validation and a
        checkpoint: the run stays resumable)."""
        cfg = self.config
        if state.rl_episodes >= cfg.rl_episodes:
            return False
        progress = self.bar(cfg.rl_episodes, "RL episodes", initial=min(state.rl_episodes, cfg.rl_episodes))
        stopped = False
        with self._collector() as collector:
            if collector is not None:  # the first round: with the weights it was due to use (saved in the checkpoint)
                if self.acting is None:
                    self.acting = self._weights_snapshot()
                collector.submit(self.acting, self.round(state.rl_episodes))
            while state.rl_episodes < cfg.rl_episodes and not stopped:
                done0 = state.rl_episodes
                spec = self.round(done0)
                t0 = time.perf_counter()
                episodes = self._collect(collector, spec, timing)
                t1 = time.perf_counter()
                timing.rl_collect_s += t1 - t0
                self._train_round(spec, episodes, t0, timing)
                timing.rl_update_s += time.perf_counter() - t1
                timing.rl_episodes += len(episodes)
                state.rl_episodes = done0 + len(episodes)
                progress.update(len(episodes))
                progress.set_postfix(eps=f"{spec.epsilons[-1]:.2f}",
                                     succ=f"{np.mean([e.event == 'success' for e in episodes]):.2f}")
                stopped = self._after_round(done0, state, timing, deadline)
        progress.close()
        return stopped

    def _collect(self, collector: ProcessCollector | None, spec: RoundSpec, timing: Timing) -> list[Episode]:
        """The episodes of round ``spec``: collected now, or (async) the worker's, which then
        starts on the next round with the weights from before this round's updates."""
        if collector is None:
            return collect_round(self.policy, self.envs, spec)
        episodes = collector.result()
        timing.rl_worker_collect_s += collector.last_busy_s
        self.acting = self._weights_snapshot()
        nxt = spec.first_episode + len(spec.seeds)
        if nxt < self.config.rl_episodes:
            collector.submit(self.acting, self.round(nxt))
        return episodes

    def _after_round(self, done0: int, state: TrainState, timing: Timing, deadline: float | None) -> bool:
        """Target copy, validation and checkpoint as the episode counts crossed their intervals;
        True if the deadline has passed with RL unfinished (then validated and checkpointed)."""
        cfg, done1 = self.config, state.rl_episodes

        def crossed(k: int) -> bool:
            return done1 // k > done0 // k or done1 == cfg.rl_episodes

        if done1 // cfg.target_update_interval > done0 // cfg.target_update_interval:
            self.updater.sync_target()
        validated = crossed(cfg.val_interval)
        if validated:
            self.validate(state, timing)
        if validated or crossed(cfg.checkpoint_interval):
            self.checkpoint()
        if deadline is not None and time.perf_counter() > deadline and done1 < cfg.rl_episodes:
            if not validated:
                self.validate(state, timing)
            self.checkpoint()
            return True
        return False

    def _train_round(self, spec: RoundSpec, episodes: list[Episode], t0: float, timing: Timing) -> None:
        """Push a round's episodes into the memory, then ``train_batches`` updates per episode."""
        cfg, m = self.config, self.memory
        kept = [keeps(cfg, e, PHASE_RL) for e in episodes]
        for e, keep in zip(episodes, kept):
            if keep:
                self.updater.refresh_next_values(m.push(stored_transitions(cfg, e)))
            timing.rl_steps += e.steps
        g = torch.Generator().manual_seed(derive_seed(cfg.seed, PHASE_BATCH, spec.first_episode))
        rows: list[EpisodeRow] = []
        for j, e in enumerate(episodes):
            lv: list[torch.Tensor] = []
            lm: list[torch.Tensor] = []
            if cfg.train_batches:
                idx = torch.randint(0, len(m), (cfg.train_batches, cfg.batch_size), generator=g)
                lv, lm = self.updater.train_on(idx, self.updater.td_targets)
            timing.rl_updates += len(lv)
            row = episode_row("rl", spec.first_episode + j, e, spec.epsilons[j], kept[j], cfg.env.gamma_step,
                              len(m), t0)
            if lv:
                row.value_loss = float(torch.stack(lv).mean())
                row.motion_loss = float(torch.stack(lm).mean())
            rows.append(row)
        if self.log is not None:
            self.log.write(rows)
