"""Imitation learning, the first phase of training: ORCA demonstrations, then epochs over them.

The demonstrations run ORCA as a continuous controller (its velocity / v_pref as the normalised
command, ``il_safety_margin`` m added to every radius) on the IL episode seeds; the replay memory
keeps those that end in success or collision. Each IL epoch is one pass over the stored
transitions in a seeded random order, in minibatches of ``batch_size`` (the last one smaller),
towards their Monte-Carlo returns.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import torch

from ..policies import ORCAPolicy
from .config import TrainConfig
from .episodes import episode_row, keeps, stored_transitions
from .memory import ReplayMemory
from .records import ILRow, Timing, TrainState
from .rollout import orca_chooser, run_episodes
from .run_folder import CSVLog
from .seeding import PHASE_IL, PHASE_SHUFFLE, derive_seed, episode_seed
from .updates import Updater
from .worlds import training_envs

__all__ = ["CHECKPOINT_EPOCHS", "Imitation"]

#: IL epochs between resumable checkpoints.
CHECKPOINT_EPOCHS = 10

Bar = Callable[..., object]  # tqdm's constructor: bar(total, desc, initial=0)


class Imitation:
    """The IL phase of one run: :meth:`collect` the demonstrations, then :meth:`train` the epochs.

    logs: the run folder's episode and IL-epoch logs (None: not logged). bar: makes progress bars.
    checkpoint: called every :data:`CHECKPOINT_EPOCHS` epochs before the last."""

    def __init__(self, config: TrainConfig, memory: ReplayMemory, updater: Updater,
                 logs: tuple[CSVLog, CSVLog] | None, bar: Bar, checkpoint: Callable[[], None]) -> None:
        self.config, self.memory, self.updater = config, memory, updater
        self.episode_log, self.epoch_log = (None, None) if logs is None else logs
        self.bar, self.checkpoint = bar, checkpoint

    def collect(self, state: TrainState, timing: Timing) -> None:
        """Run the ``il_episodes`` ORCA demonstrations, ``num_envs`` at a time, into the memory
        (``state.il_kept``: how many it kept) and the episode log."""
        cfg, memory = self.config, self.memory
        if cfg.il_episodes == 0:
            return
        t0 = time.perf_counter()
        envs = training_envs(cfg, cfg.num_envs, "continuous")
        orca = ORCAPolicy(envs[0].observation_space, envs[0].action_space, config=cfg.env,
                          safety_margin=cfg.il_safety_margin)
        seeds = [episode_seed(cfg.seed, PHASE_IL, i) for i in range(cfg.il_episodes)]
        choose = orca_chooser(orca)
        progress = self.bar(cfg.il_episodes, "IL demos")
        kept = 0
        for start in range(0, len(seeds), len(envs)):
            wave = seeds[start : start + len(envs)]
            rows = []
            for j, e in enumerate(run_episodes(envs, wave, choose)):
                keep = keeps(cfg, e, PHASE_IL)
                if keep:
                    memory.push(stored_transitions(cfg, e))
                    kept += 1
                rows.append(episode_row("il", start + j, e, None, keep, cfg.env.gamma_step, len(memory), t0))
                timing.il_steps += e.steps
            if self.episode_log is not None:
                self.episode_log.write(rows)
            progress.update(len(wave))
        progress.close()
        state.il_kept = kept
        timing.il_episodes += cfg.il_episodes
        timing.il_collect_s += time.perf_counter() - t0

    def train(self, state: TrainState, timing: Timing) -> None:
        """The IL epochs from ``state.il_epoch`` on (a resumed run continues where it stopped)."""
        cfg = self.config
        if len(self.memory) == 0 or cfg.il_epochs == 0:
            state.il_epoch = cfg.il_epochs
            return
        progress = self.bar(cfg.il_epochs, "IL epochs", initial=state.il_epoch)
        while state.il_epoch < cfg.il_epochs:
            row = self._epoch(state.il_epoch)
            timing.il_train_s += row.wall_s
            timing.il_updates += row.updates
            state.il_epoch = row.epoch + 1
            if self.epoch_log is not None:
                self.epoch_log.write([row])
            progress.update(1)
            progress.set_postfix(value_loss=f"{row.value_loss:.4f}")
            if state.il_epoch % CHECKPOINT_EPOCHS == 0 and state.il_epoch < cfg.il_epochs:
                self.checkpoint()
        progress.close()

    def _epoch(self, epoch: int) -> ILRow:
        """One pass over the memory's n transitions towards their Monte-Carlo returns."""
        cfg, n, mc = self.config, len(self.memory), self.memory.mc_value
        t0 = time.perf_counter()
        g = torch.Generator().manual_seed(derive_seed(cfg.seed, PHASE_SHUFFLE, epoch))
        perm = torch.randperm(n, generator=g)
        lv, lm = [], []
        full = n // cfg.batch_size * cfg.batch_size
        if full:
            a, b = self.updater.train_on(perm[:full].view(-1, cfg.batch_size), lambda idx: mc[idx])
            lv += a
            lm += b
        if full < n:  # the last, smaller minibatch
            a, b = self.updater.update(perm[full:], mc[perm[full:]])
            lv.append(a)
            lm.append(b)
        return ILRow(epoch=epoch, value_loss=float(torch.stack(lv).mean()), motion_loss=float(torch.stack(lm).mean()),
                     samples=n, updates=len(lv), wall_s=time.perf_counter() - t0)
