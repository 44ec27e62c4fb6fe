"""RL experience collection in a second process, so that acting and updating use both cores.

The trainer runs RL in rounds of ``num_envs`` episodes; after each round come its
``train_batches`` updates per episode. With :class:`ProcessCollector` the episodes of round k+1
are collected by a worker process *while* round k's updates run, with the policy weights as they
were before round k's updates (a one-round lag; the same seed and settings still give the same
run, since what the worker receives is fixed by the schedule, not by timing).

The worker builds its own envs and policy (``make_policy`` from the method name and keyword
arguments) once; per round it receives the weights, the episode seeds, the exploration rates
and the exploration RNG key, and sends back the finished :class:`~.rollout.Episode` objects.
Nothing is shared but the pipe. A worker that fails or dies raises :class:`CollectorError` in
the trainer with its traceback or exit code; nothing waits forever.
"""

from __future__ import annotations

import multiprocessing as mp
import time
import traceback
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
import torch

__all__ = ["RoundSpec", "ProcessCollector", "CollectorError", "collect_round"]


class CollectorError(RuntimeError):
    """The collection worker failed; the message carries its traceback or exit code."""


@dataclass(frozen=True)
class RoundSpec:
    """One round of RL episodes: env seeds, the epsilon of each, the exploration RNG key."""

    first_episode: int
    seeds: tuple[int, ...]
    epsilons: tuple[float, ...]
    rng_key: tuple[int, ...]


def collect_round(policy, envs: Sequence, spec: RoundSpec) -> list:
    """The episodes of ``spec`` (epsilon-greedy over the policy's planner, batched across envs)."""
    from .rollout import planner_chooser, run_episodes

    rng = np.random.default_rng(list(spec.rng_key))
    with torch.no_grad():
        return run_episodes(envs[: len(spec.seeds)], list(spec.seeds),
                            planner_chooser(policy, list(spec.epsilons), rng))


def _worker(conn, method: str, policy_kwargs: dict[str, Any], env_config: dict[str, Any], num_envs: int,
            worlds: list) -> None:
    try:
        torch.set_num_threads(1)
        torch.set_flush_denormal(True)  # as the trainer (see trainer.flush_denormals)
        from crowdnav_env import CrowdNavConfig

        from ..policies import make_policy
        from .rollout import make_envs
        from .worlds import make_mix_envs, normalize_worlds

        config = CrowdNavConfig.from_kwargs(**env_config)
        if worlds:  # the trainer's mix: the same worlds, the same seed -> world draw
            envs = make_mix_envs(normalize_worlds(worlds, config), config, num_envs, action_type="discrete")
        else:
            envs = make_envs(config, num_envs, action_type="discrete")
        policy = make_policy(method, envs[0].observation_space, envs[0].action_space, config=config, **policy_kwargs)
        conn.send(("ready", None))
        while True:
            msg = conn.recv()
            if msg is None:
                return
            weights, spec = msg
            policy.load_state_dict(weights)
            t0 = time.perf_counter()
            episodes = collect_round(policy, envs, spec)
            conn.send(("ok", (episodes, time.perf_counter() - t0)))
    except (EOFError, KeyboardInterrupt, BrokenPipeError):
        return
    except BaseException:  # report anything else to the trainer instead of dying silently
        try:
            conn.send(("error", traceback.format_exc()))
        except Exception:
            pass


class ProcessCollector:
    """A worker process collecting rounds of RL episodes; ``submit`` one round, then ``result``.

    method / policy_kwargs: as :func:`rgl_agent.make_policy` (``config`` is added from
    ``env_config``). worlds: ``TrainConfig.worlds`` as JSON (``[[weight, settings], ...]``; empty
    or None: ``env_config`` alone), for a run on a mix of worlds. At most one round is in flight.
    Use as a context manager (or call :meth:`close`): the worker is stopped and joined, terminated
    if it does not exit."""

    #: seconds ``result`` waits for a round before it gives up (a round takes about a second)
    timeout_s = 600.0

    def __init__(self, method: str, policy_kwargs: dict[str, Any], env_config: dict[str, Any], num_envs: int,
                 worlds: list | None = None) -> None:
        ctx = mp.get_context("spawn")  # no fork of a process holding torch threads
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_worker,
                                 args=(child, method, policy_kwargs, env_config, num_envs, worlds or []),
                                 name="crowdnav-collector", daemon=True)
        self._proc.start()
        child.close()
        self._in_flight: RoundSpec | None = None
        self.last_busy_s = 0.0  # the worker's own collection time for the last round (s)
        self._receive()  # "ready": construction errors surface here

    def submit(self, weights: dict[str, torch.Tensor], spec: RoundSpec) -> None:
        """Start collecting ``spec`` with ``weights`` (a state dict; pickled, so copied, by ``send``
        before this returns: the caller may go on changing the tensors)."""
        if self._in_flight is not None:
            raise CollectorError(f"round {self._in_flight.first_episode} is still in flight; call result() first")
        try:
            self._conn.send((weights, spec))
        except (BrokenPipeError, OSError) as e:
            self._proc.join(1.0)
            raise CollectorError(f"the collection worker died (exit code {self._proc.exitcode})") from e
        self._in_flight = spec

    def result(self) -> list:
        """The episodes of the submitted round (waits for them)."""
        if self._in_flight is None:
            raise CollectorError("no round was submitted")
        episodes, busy = self._receive()
        self._in_flight = None
        self.last_busy_s = busy
        return episodes

    def _receive(self):
        deadline = time.monotonic() + self.timeout_s
        while not self._conn.poll(0.5):
            if not self._proc.is_alive():
                raise CollectorError(f"the collection worker died (exit code {self._proc.exitcode})")
            if time.monotonic() > deadline:
                raise CollectorError(f"the collection worker sent nothing for {self.timeout_s:.0f} s")
        try:
            kind, payload = self._conn.recv()
        except EOFError as e:
            raise CollectorError(f"the collection worker closed its pipe (exit code {self._proc.exitcode})") from e
        if kind == "error":
            raise CollectorError(f"the collection worker failed:\n{payload}")
        return payload

    def close(self) -> None:
        if self._proc.is_alive():
            try:
                self._conn.send(None)
            except (BrokenPipeError, OSError):
                pass
            self._proc.join(5.0)
            if self._proc.is_alive():
                self._proc.terminate()
                self._proc.join(5.0)
        self._conn.close()

    def __enter__(self) -> "ProcessCollector":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
