"""Algorithm 1 of the paper: imitation learning from ORCA, then deep V-learning with planning.

:class:`Trainer` is the SB3-style algorithm object: ``Trainer(config, out_dir).learn()``,
``save(path)`` (the policy, in the agent's safetensors format), ``Trainer.load(run_dir)``
(resume), ``predict(observation)``. A run folder holds:

- ``config.json``: the :class:`~rgl_agent.training.config.TrainConfig` (every hyperparameter);
- ``last.pt``: the resumable checkpoint (weights, target network, optimiser, replay memory,
  counters), written atomically, read with ``torch.load(weights_only=True)``;
- ``best.safetensors``: the policy with the best validation average return so far;
  ``final.safetensors``: the policy at the end;
- ``episodes.csv`` (one row per episode, both phases: outcome, epsilon, losses), ``il.csv``
  (one row per IL epoch), ``val.csv`` (one row per validation), ``timing.json``.

With ``async_collection`` (the default) RL episodes are collected by a worker process started
with the ``spawn`` method (:mod:`rgl_agent.training.collector`): a script that calls
:meth:`Trainer.learn` must guard its entry point with ``if __name__ == "__main__":``, as for any
Python multiprocessing (the ``crowdnav-train`` command and notebooks need nothing).
"""

from __future__ import annotations

import contextlib
import copy
import csv
import json
import math
import shutil
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
from crowdnav_env import TRAIN_SEED_RANGE, benchmark_seeds

from ..nets import MPRGLValueNetwork, init_relational_graphs
from ..policies import ORCAPolicy, PlanningPolicy, make_policy
from .checkpoint import atomic_write_text, load_checkpoint, save_checkpoint
from .collector import ProcessCollector, RoundSpec, collect_round
from .config import TrainConfig
from .fused import FusedGraphs, can_fuse
from .memory import ReplayMemory, td_targets
from .rollout import Episode, discounted_returns, evaluate, make_envs, orca_chooser, planner_chooser, run_episodes

__all__ = ["flush_denormals", "Trainer", "episode_seed", "derive_seed", "RunFolderError"]

PHASE_IL, PHASE_RL, PHASE_EXPLORE, PHASE_BATCH, PHASE_SHUFFLE, PHASE_INIT = 1, 2, 3, 4, 5, 6
EPISODE_FIELDS = ["phase", "episode", "seed", "epsilon", "event", "steps", "return_t0", "avg_return", "kept",
                  "value_loss", "motion_loss", "memory", "wall_s"]
IL_FIELDS = ["epoch", "value_loss", "motion_loss", "samples", "updates", "wall_s"]
VAL_FIELDS = ["rl_episode", "success", "collision", "timeout", "extra_time", "avg_return", "max_diff", "best", "wall_s"]


class RunFolderError(RuntimeError):
    """The output folder holds another run (different settings) and --overwrite was not given."""


def derive_seed(*keys: int) -> int:
    """A 63-bit seed from integer keys (the run seed first), independent across keys."""
    a, b = np.random.SeedSequence([int(k) for k in keys]).generate_state(2, np.uint32)
    return (int(a) << 31) ^ int(b)


def episode_seed(seed: int, phase: int, index: int) -> int:
    """The env seed of training episode ``index`` of ``phase``, in ``TRAIN_SEED_RANGE``."""
    lo, hi = TRAIN_SEED_RANGE
    return lo + derive_seed(seed, phase, index) % (hi - lo)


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
    ~1 ms less per update than the per-parameter loop at these sizes)."""
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except (RuntimeError, TypeError, ValueError):
        return torch.optim.Adam(params, lr=lr)


class _CSV:
    def __init__(self, path: Path, fields: list[str]) -> None:
        self.path, self.fields = path, fields
        if not path.exists():
            with open(path, "w", newline="") as f:
                csv.writer(f).writerow(fields)

    def write(self, rows: list[dict[str, Any]]) -> None:
        with open(self.path, "a", newline="") as f:
            w = csv.DictWriter(f, self.fields)
            for r in rows:
                w.writerow({k: _fmt(r.get(k, "")) for k in self.fields})

    def keep(self, pred: Callable[[dict[str, str]], bool]) -> None:
        """Drop rows written after the checkpoint being resumed, and any row a kill cut short
        (missing fields, or fields the predicate cannot parse)."""

        def ok(r: dict[str, str]) -> bool:
            if None in r or None in r.values():
                return False
            try:
                return bool(pred(r))
            except (TypeError, ValueError):
                return False

        with open(self.path, newline="") as f:
            rows = [r for r in csv.DictReader(f) if ok(r)]
        text = ",".join(self.fields) + "\n"
        tmp = self.path.with_suffix(".tmp")
        with open(tmp, "w", newline="") as f:
            f.write(text)
            w = csv.DictWriter(f, self.fields)
            w.writerows(rows)
        tmp.replace(self.path)


def _fmt(v: Any) -> Any:
    if isinstance(v, float):
        return f"{v:.6g}"
    return v


class Trainer:
    """Train one method (``config.method``) with Algorithm 1; see the module docstring.

    out_dir: run folder (None: nothing is written, no resume). If it holds a run with the same
    settings, :meth:`learn` resumes from its last checkpoint; a run with other settings raises
    :class:`RunFolderError` unless ``overwrite`` (which deletes the folder's contents).
    ``rl_episodes`` alone may differ (a resumed run can be extended). progress: tqdm bars.
    """

    def __init__(self, config: TrainConfig, out_dir: str | Path | None = None, overwrite: bool = False,
                 progress: bool = True) -> None:
        self.config = config
        self.progress = progress
        torch.set_num_threads(config.torch_threads)
        cfg = config
        self.env_config = cfg.env
        self.envs = make_envs(cfg.env, cfg.num_envs, action_type="discrete")
        obs_space, act_space = self.envs[0].observation_space, self.envs[0].action_space
        self.slots = int(obs_space["humans"].shape[0])
        kwargs: dict[str, Any] = {"config": cfg.env, "seed": cfg.seed, "mask_terminal": cfg.mask_terminal}
        if cfg.planning_depth is not None:
            kwargs["depth"] = cfg.planning_depth
        if cfg.planning_width is not None:
            kwargs["width"] = cfg.planning_width
        for frame in ("value_frame", "motion_frame"):
            if getattr(cfg, frame) != "world":
                kwargs[frame] = getattr(cfg, frame)
        self.policy: PlanningPolicy = make_policy(cfg.method, obs_space, act_space, **kwargs)  # type: ignore[assignment]
        self._policy_kwargs = {k: v for k, v in kwargs.items() if k != "config"}
        self._acting: dict[str, torch.Tensor] | None = None  # async collection: the weights of the round in flight
        self.value_net = self.policy.value_net
        self.motion_net = self.policy.motion_net
        if cfg.graph_init != "xavier":  # the policies draw xavier; the other schemes re-draw W_a, W(l)
            g = torch.Generator().manual_seed(derive_seed(cfg.seed, PHASE_INIT, 0))
            for net in (self.value_net, self.motion_net):
                if net is not None:
                    init_relational_graphs(net, cfg.graph_init, g)
        self.target_net = copy.deepcopy(self.value_net).requires_grad_(False)
        self.fused = FusedGraphs(self.value_net, self.motion_net) if cfg.fused_update and can_fuse(self.value_net, self.motion_net) else None
        if self.fused is not None:
            params = self.fused.optimizer_params()
        else:
            params = list(self.value_net.parameters()) + (list(self.motion_net.parameters()) if self.motion_net is not None else [])
        self.optimizer = _adam(params, cfg.il_lr)
        self.memory = ReplayMemory(cfg.memory_capacity, self.slots)
        self.gamma = cfg.env.gamma_step
        self._zero = torch.zeros(())
        self.state: dict[str, Any] = {"stage": "start", "il_epoch": 0, "rl_episodes": 0, "best_val": -math.inf,
                                      "best_episode": -1, "il_kept": 0}
        self.timing: dict[str, float] = {"il_collect_s": 0.0, "il_train_s": 0.0, "rl_collect_s": 0.0,
                                         "rl_update_s": 0.0, "val_s": 0.0, "il_episodes": 0, "il_updates": 0,
                                         "rl_episodes": 0, "rl_updates": 0, "rl_steps": 0, "il_steps": 0,
                                         "rl_worker_collect_s": 0.0}
        self._val_envs = None
        self.out = None if out_dir is None else Path(out_dir)
        if self.out is not None:
            self._prepare_out(overwrite)

    # ------------------------------------------------------------------ run folder
    def _prepare_out(self, overwrite: bool) -> None:
        out = self.out
        cfg_path = out / "config.json"
        if out.exists() and not out.is_dir():
            raise RunFolderError(f"{out} exists and is not a folder; choose another run folder")
        if out.exists() and any(out.iterdir()):
            if overwrite:
                shutil.rmtree(out)
            elif cfg_path.exists():
                old = TrainConfig.load(cfg_path)
                if old.replace(rl_episodes=self.config.rl_episodes) != self.config:
                    diff = {k: (v, self.config.to_dict()[k]) for k, v in old.to_dict().items() if self.config.to_dict()[k] != v}
                    raise RunFolderError(
                        f"{out} holds a run with other settings {diff} (old, new); pass overwrite=True "
                        "(--overwrite) to replace it or choose another folder")
            else:
                raise RunFolderError(f"{out} exists and is not a run folder; pass overwrite=True (--overwrite) or choose another")
        out.mkdir(parents=True, exist_ok=True)
        for stale in out.glob(".*.tmp"):  # left by a process killed mid-write (atomic writes never rename them)
            stale.unlink()
        self.config.save(cfg_path)
        self.log_episodes = _CSV(out / "episodes.csv", EPISODE_FIELDS)
        self.log_il = _CSV(out / "il.csv", IL_FIELDS)
        self.log_val = _CSV(out / "val.csv", VAL_FIELDS)
        if (out / "last.pt").exists():
            self._restore(load_checkpoint(out / "last.pt"))
            st = self.state
            stage_rank = {"start": 0, "il_collected": 1, "rl": 2, "done": 3}[st["stage"]]
            self.log_episodes.keep(lambda r: (r["phase"] == "il" and stage_rank >= 1)
                                   or (r["phase"] == "rl" and int(r["episode"]) < st["rl_episodes"]))
            self.log_il.keep(lambda r: int(r["epoch"]) < st["il_epoch"])
            self.log_val.keep(lambda r: stage_rank >= 2 and int(r["rl_episode"]) <= st["rl_episodes"])
        else:
            for log in (self.log_episodes, self.log_il, self.log_val):
                log.keep(lambda r: False)

    def _checkpoint(self) -> None:
        if self.out is None:
            return
        state = {
            "format": "rgl_agent.training.checkpoint", "version": 1,
            "state": {k: (float(v) if isinstance(v, float) else v) for k, v in self.state.items()},
            "timing": dict(self.timing),
            "policy": self.policy.state_dict(),
            "target": self.target_net.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "memory": self.memory.state_dict(),
        }
        if self._acting is not None:
            state["acting"] = self._acting
        save_checkpoint(self.out / "last.pt", state)
        atomic_write_text(self.out / "timing.json", json.dumps(self.timing_report(), indent=2) + "\n")

    def _restore(self, ck: dict[str, Any]) -> None:
        self.state.update(ck["state"])
        self.timing.update(ck["timing"])
        self.policy.load_state_dict(ck["policy"])
        self.target_net.load_state_dict(ck["target"])
        self.optimizer.load_state_dict(ck["optimizer"])
        self.memory.load_state_dict(ck["memory"])
        self._acting = ck.get("acting")  # absent: the next round acts with the restored weights

    # ------------------------------------------------------------------ SB3-style API
    def learn(self, progress_bar: bool | None = None, stop_after_s: float | None = None) -> "Trainer":
        """Run (or resume) the whole schedule: IL demonstrations, IL epochs, RL episodes.

        stop_after_s: wall-clock budget in s; once spent, RL stops after the current round with
        a checkpoint (the run stays resumable and not "done"; ``self.stopped_early`` is set).
        Runs with denormal floats flushed to zero (:func:`flush_denormals`)."""
        if progress_bar is not None:
            self.progress = progress_bar
        self._deadline = None if stop_after_s is None else time.perf_counter() + stop_after_s
        self.stopped_early = False
        with flush_denormals():
            self._run_schedule()
        return self

    def _run_schedule(self) -> None:
        st = self.state
        if st["stage"] == "start":
            self._collect_demonstrations()
            st["stage"] = "il_collected"
            self._checkpoint()
        if st["stage"] == "il_collected":
            self._imitation_learning()
            self.optimizer.param_groups[0]["lr"] = self.config.rl_lr
            for g in self.optimizer.param_groups:
                g["lr"] = self.config.rl_lr
            self._update_target()
            st["stage"] = "rl"
            self._validate()
            self._checkpoint()
        if st["stage"] in ("rl", "done"):
            self._reinforcement_learning()
            if self.stopped_early:
                return
            st["stage"] = "done"
            self._checkpoint()
            if self.out is not None:
                self.policy.save(self.out / "final.safetensors")
                if not (self.out / "best.safetensors").exists():
                    self.policy.save(self.out / "best.safetensors")

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        """The policy's SB3 ``predict`` (greedy planning)."""
        return self.policy.predict(observation, state, episode_start, deterministic)

    def save(self, path: str | Path) -> None:
        """Write the current policy (agent safetensors format, loadable by ``load_policy``)."""
        self.policy.save(path)

    @classmethod
    def load(cls, run_dir: str | Path, progress: bool = True, **changes: Any) -> "Trainer":
        """The trainer of an existing run folder, at its last checkpoint (``learn()`` resumes).
        ``changes`` may extend ``rl_episodes``."""
        config = TrainConfig.load(Path(run_dir) / "config.json")
        if changes:
            config = config.replace(**changes)
        return cls(config, run_dir, progress=progress)

    # ------------------------------------------------------------------ updates
    def _value(self, net: torch.nn.Module, robot, humans, mask) -> torch.Tensor:
        """V of plain states robot (B, 9), humans (B, N, 5), mask (B, N) -> (B,)."""
        if isinstance(net, MPRGLValueNetwork):
            # one robot state per graph: the plain relational graph (robot row only) is the same
            # function as the planner's shared-human path and cheaper to differentiate
            return net.head(net.graph(robot, humans, mask, robot_row_only=True)[0][..., 0, :])[..., 0]
        return net(robot[:, None], humans, mask)[:, 0]

    def _step(self, robot, humans, mask, target, next_humans) -> tuple[torch.Tensor, torch.Tensor]:
        """One fused Adam step on the value loss plus (MP-RGL) the motion loss: both networks'
        parameters are disjoint, so one optimiser over the sum equals two separate updates."""
        if self.fused is not None:  # MP-RGL, RGL-Linear: the losses and their gradients by hand (no autograd graph)
            loss_v, loss_m = self.fused.loss_and_grad(robot, humans, mask, target, next_humans, self.config.motion_loss_weight)
            self.optimizer.step()
            return loss_v, loss_m
        v = self._value(self.value_net, robot, humans, mask)
        loss_v = torch.nn.functional.mse_loss(v, target)
        loss = loss_v
        if self.motion_net is not None:
            # prediction and true next humans in the frame the motion network predicts in
            pred, true_next = self.motion_net.prediction_and_target(robot, humans, mask, next_humans)
            w = mask[..., None]
            loss_m = (((pred - true_next) ** 2) * w).sum() / (w.sum() * pred.shape[-1]).clamp(min=1.0)
            loss = loss + self.config.motion_loss_weight * loss_m
        else:
            loss_m = self._zero
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        return loss_v.detach(), loss_m.detach()

    def _train_on(self, idx: torch.Tensor, target_fn) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        """Updates on the minibatches idx (U, B) of memory rows: every tensor of all U minibatches
        is gathered in one indexing op per field (no per-sample Python work), ``target_fn(idx)``
        gives their value targets (U, B) at once (the target network is fixed meanwhile)."""
        m = self.memory
        robot, humans, mask = m.robot[idx], m.humans[idx], m.mask[idx]
        nxt = m.next_humans[idx] if self.motion_net is not None else [None] * len(idx)
        target = target_fn(idx)
        lv, lm = [], []
        for u in range(len(idx)):
            a, b = self._step(robot[u], humans[u], mask[u], target[u], nxt[u])
            lv.append(a)
            lm.append(b)
        return lv, lm

    def _update(self, idx: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """One update on memory rows ``idx`` (B,) towards ``target`` (B,)."""
        m = self.memory
        return self._step(m.robot[idx], m.humans[idx], m.mask[idx], target,
                          m.next_humans[idx] if self.motion_net is not None else None)

    def _keeps(self, e: Episode, phase: int) -> bool:
        """Whether the replay memory receives episode ``e`` of ``phase`` (PHASE_IL or PHASE_RL):
        episodes that end in success or collision always; RL timeouts unless
        ``rl_store_timeouts=False`` (RGL's explorer); IL timeouts never."""
        return e.event in ("success", "collision") or (phase == PHASE_RL and self.config.rl_store_timeouts)

    def _stored_transitions(self, e: Episode) -> dict[str, torch.Tensor]:
        """What the replay memory receives of episode ``e`` (IL and RL): all its transitions, or all
        but the last with ``store_last_transition=False`` (the RGL ablation)."""
        return e.transitions(self.gamma, drop_last=not self.config.store_last_transition)

    def _update_target(self) -> None:
        self.target_net.load_state_dict(self.value_net.state_dict())
        self.memory.refresh_next_values(lambda r, h, k: self._value(self.target_net, r, h, k))

    # ------------------------------------------------------------------ imitation learning
    def _collect_demonstrations(self) -> None:
        cfg = self.config
        if cfg.il_episodes == 0:
            return
        t0 = time.perf_counter()
        envs = make_envs(cfg.env, cfg.num_envs, action_type="continuous")
        orca = ORCAPolicy(envs[0].observation_space, envs[0].action_space, config=cfg.env, safety_margin=cfg.il_safety_margin)
        seeds = [episode_seed(cfg.seed, PHASE_IL, i) for i in range(cfg.il_episodes)]
        choose = orca_chooser(orca, cfg.env.robot_v_pref)
        bar = self._bar(cfg.il_episodes, "IL demos")
        kept = 0
        for start in range(0, len(seeds), len(envs)):
            wave = seeds[start : start + len(envs)]
            eps = run_episodes(envs, wave, choose)
            rows = []
            for j, e in enumerate(eps):
                keep = self._keeps(e, PHASE_IL)
                if keep:
                    self.memory.push(self._stored_transitions(e))
                    kept += 1
                rows.append(self._episode_row("il", start + j, e, None, keep, t0))
                self.timing["il_steps"] += e.steps
            if self.out is not None:
                self.log_episodes.write(rows)
            bar.update(len(wave))
        bar.close()
        self.state["il_kept"] = kept
        self.timing["il_episodes"] += cfg.il_episodes
        self.timing["il_collect_s"] += time.perf_counter() - t0

    def _imitation_learning(self) -> None:
        cfg = self.config
        n = len(self.memory)
        if n == 0 or cfg.il_epochs == 0:
            self.state["il_epoch"] = cfg.il_epochs
            return
        bar = self._bar(cfg.il_epochs, "IL epochs", initial=self.state["il_epoch"])
        mc = self.memory.mc_value
        while self.state["il_epoch"] < cfg.il_epochs:
            epoch = self.state["il_epoch"]
            t0 = time.perf_counter()
            g = torch.Generator().manual_seed(derive_seed(cfg.seed, PHASE_SHUFFLE, epoch))
            perm = torch.randperm(n, generator=g)
            lv, lm = [], []
            full = n // cfg.batch_size * cfg.batch_size
            if full:
                a, b = self._train_on(perm[:full].view(-1, cfg.batch_size), lambda idx: mc[idx])
                lv += a
                lm += b
            if full < n:  # the last, smaller minibatch
                a, b = self._update(perm[full:], mc[perm[full:]])
                lv.append(a)
                lm.append(b)
            dt = time.perf_counter() - t0
            self.timing["il_train_s"] += dt
            self.timing["il_updates"] += len(lv)
            self.state["il_epoch"] = epoch + 1
            row = {"epoch": epoch, "value_loss": float(torch.stack(lv).mean()), "motion_loss": float(torch.stack(lm).mean()),
                   "samples": n, "updates": len(lv), "wall_s": dt}
            if self.out is not None:
                self.log_il.write([row])
            bar.update(1)
            bar.set_postfix(value_loss=f"{row['value_loss']:.4f}")
            if (epoch + 1) % 10 == 0 and epoch + 1 < cfg.il_epochs:
                self._checkpoint()
        bar.close()

    # ------------------------------------------------------------------ reinforcement learning
    def _round(self, done0: int) -> RoundSpec:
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
        return ProcessCollector(self.config.method, self._policy_kwargs, self.env_config.to_dict(), self.config.num_envs)

    def _reinforcement_learning(self) -> None:
        cfg = self.config
        st = self.state
        if st["rl_episodes"] >= cfg.rl_episodes:
            return
        bar = self._bar(cfg.rl_episodes, "RL episodes", initial=min(st["rl_episodes"], cfg.rl_episodes))
        with self._collector() as collector:
            if collector is not None:  # the first round: with the weights it was due to use (saved in the checkpoint)
                if self._acting is None:
                    self._acting = self._weights_snapshot()
                collector.submit(self._acting, self._round(st["rl_episodes"]))
            while st["rl_episodes"] < cfg.rl_episodes:
                done0 = st["rl_episodes"]
                spec = self._round(done0)
                t0 = time.perf_counter()
                if collector is None:
                    episodes = collect_round(self.policy, self.envs, spec)
                else:
                    episodes = collector.result()
                    self.timing["rl_worker_collect_s"] += collector.last_busy_s
                    # the next round is collected during this round's updates, with the weights from before them
                    self._acting = self._weights_snapshot()
                    if done0 + len(spec.seeds) < cfg.rl_episodes:
                        collector.submit(self._acting, self._round(done0 + len(spec.seeds)))
                t1 = time.perf_counter()
                self.timing["rl_collect_s"] += t1 - t0
                self._train_round(spec, episodes, t0)
                self.timing["rl_update_s"] += time.perf_counter() - t1
                n = len(episodes)
                self.timing["rl_episodes"] += n
                st["rl_episodes"] = done1 = done0 + n
                bar.update(n)
                bar.set_postfix(eps=f"{spec.epsilons[-1]:.2f}", succ=f"{np.mean([e.event == 'success' for e in episodes]):.2f}")

                def crossed(k: int) -> bool:
                    return done1 // k > done0 // k or done1 == cfg.rl_episodes

                if done1 // cfg.target_update_interval > done0 // cfg.target_update_interval:
                    self._update_target()
                validated = False
                if crossed(cfg.val_interval):
                    self._validate()
                    validated = True
                if validated or crossed(cfg.checkpoint_interval):
                    self._checkpoint()
                if self._deadline is not None and time.perf_counter() > self._deadline and st["rl_episodes"] < cfg.rl_episodes:
                    self.stopped_early = True
                    if not validated:
                        self._validate()
                    self._checkpoint()
                    break
        bar.close()

    def _train_round(self, spec: RoundSpec, episodes: list[Episode], t0: float) -> None:
        """Push a round's episodes into the memory, then ``train_batches`` updates per episode."""
        cfg = self.config
        m = self.memory
        kept = [self._keeps(e, PHASE_RL) for e in episodes]
        for e, keep in zip(episodes, kept):
            if keep:
                idx = m.push(self._stored_transitions(e))
                m.refresh_next_values(lambda r, h, k: self._value(self.target_net, r, h, k), idx)
            self.timing["rl_steps"] += e.steps
        g = torch.Generator().manual_seed(derive_seed(cfg.seed, PHASE_BATCH, spec.first_episode))
        rows = []
        for j, e in enumerate(episodes):
            lv, lm = [], []
            if cfg.train_batches:
                idx = torch.randint(0, len(m), (cfg.train_batches, cfg.batch_size), generator=g)
                lv, lm = self._train_on(idx, lambda i: td_targets(m.reward[i], m.next_value[i], m.done[i], self.gamma))
            self.timing["rl_updates"] += len(lv)
            row = self._episode_row("rl", spec.first_episode + j, e, spec.epsilons[j], kept[j], t0)
            if lv:
                row["value_loss"] = float(torch.stack(lv).mean())
                row["motion_loss"] = float(torch.stack(lm).mean())
            rows.append(row)
        if self.out is not None:
            self.log_episodes.write(rows)

    def _validate(self) -> dict[str, float] | None:
        cfg = self.config
        if cfg.val_episodes == 0:
            return None
        t0 = time.perf_counter()
        seeds = benchmark_seeds("val")[: cfg.val_episodes]
        if self._val_envs is None:
            self._val_envs = make_envs(cfg.env, min(len(seeds), 100), action_type="discrete")
        summary = evaluate(self.policy, seeds, cfg.env, envs=self._val_envs)
        better = summary["avg_return"] > self.state["best_val"]
        if better:
            self.state["best_val"] = summary["avg_return"]
            self.state["best_episode"] = self.state["rl_episodes"]
            if self.out is not None:
                self.policy.save(self.out / "best.safetensors")
        dt = time.perf_counter() - t0
        self.timing["val_s"] += dt
        if self.out is not None:
            self.log_val.write([{"rl_episode": self.state["rl_episodes"], **summary, "best": int(better), "wall_s": dt}])
        self.last_validation = summary
        return summary

    # ------------------------------------------------------------------ helpers
    def _episode_row(self, phase: str, i: int, e: Episode, epsilon, kept: bool, t0: float) -> dict[str, Any]:
        g = discounted_returns(e.rewards, self.gamma)
        return {"phase": phase, "episode": i, "seed": e.seed, "epsilon": "" if epsilon is None else epsilon,
                "event": e.event, "steps": e.steps, "return_t0": float(g[0]) if len(g) else 0.0,
                "avg_return": float(g.mean()) if len(g) else 0.0, "kept": int(kept), "memory": len(self.memory),
                "wall_s": time.perf_counter() - t0}

    def _bar(self, total: int, desc: str, initial: int = 0):
        from tqdm.auto import tqdm

        return tqdm(total=total, desc=desc, initial=initial, disable=not self.progress, dynamic_ncols=True, leave=False)

    def timing_report(self) -> dict[str, Any]:
        t = self.timing

        def rate(a, b):
            return a / b if b else None

        return {
            **t,
            "il_collect_episodes_per_s": rate(t["il_episodes"], t["il_collect_s"]),
            "il_ms_per_update": rate(1000 * t["il_train_s"], t["il_updates"]),
            "rl_episodes_per_s": rate(t["rl_episodes"], t["rl_collect_s"] + t["rl_update_s"]),
            "rl_collect_episodes_per_s": rate(t["rl_episodes"], t["rl_collect_s"]),
            "rl_worker_collect_episodes_per_s": rate(t["rl_episodes"], t["rl_worker_collect_s"]),
            "rl_ms_per_update": rate(1000 * t["rl_update_s"], t["rl_updates"]),
            "rl_ms_per_step_collect": rate(1000 * t["rl_collect_s"], t["rl_steps"]),
        }
