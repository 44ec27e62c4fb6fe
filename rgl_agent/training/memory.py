"""Replay memory as preallocated torch tensors (no Python object per transition).

A transition is (s, r, s', done) in the world-frame observation layout: robot (9,), humans
(N, 5), mask (N,) for s and s', plus ``mc_value`` (the Monte-Carlo return from s, used by
imitation learning) and ``next_value``: V_target(s') cached for the current target network
(:meth:`ReplayMemory.refresh_next_values` recomputes it when the target network is copied;
between copies the target network is fixed, so the cache equals computing it per minibatch).
"""

from __future__ import annotations

from typing import Callable

import torch

__all__ = ["ReplayMemory", "td_targets"]

FIELDS = ("robot", "humans", "mask", "reward", "done", "next_robot", "next_humans", "next_mask", "mc_value",
          "next_value")


def td_targets(reward: torch.Tensor, next_value: torch.Tensor, done: torch.Tensor, gamma: float) -> torch.Tensor:
    """r + gamma * V_target(s') * (1 - done): the bootstrap is masked at terminal transitions
    (success or collision); a truncated (timeout) transition is not terminal and bootstraps."""
    return reward + gamma * next_value * (1.0 - done.to(reward.dtype))


class ReplayMemory:
    """Circular buffer of ``capacity`` transitions with ``slots`` human rows each."""

    def __init__(self, capacity: int, slots: int) -> None:
        self.capacity, self.slots = int(capacity), int(slots)
        c, n = self.capacity, self.slots
        self.robot = torch.zeros(c, 9)
        self.humans = torch.zeros(c, n, 5)
        self.mask = torch.zeros(c, n)
        self.reward = torch.zeros(c)
        self.done = torch.zeros(c)
        self.next_robot = torch.zeros(c, 9)
        self.next_humans = torch.zeros(c, n, 5)
        self.next_mask = torch.zeros(c, n)
        self.mc_value = torch.zeros(c)
        self.next_value = torch.zeros(c)
        self.ptr = 0  # next write position
        self.size = 0

    def __len__(self) -> int:
        return self.size

    def push(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """Append T transitions (dict of tensors with leading dim T); returns their indices."""
        t = int(batch["reward"].shape[0])
        idx = (self.ptr + torch.arange(t)) % self.capacity
        for k in FIELDS:
            if k in batch:
                getattr(self, k)[idx] = batch[k].to(getattr(self, k).dtype)
            elif k not in ("next_value",):
                raise KeyError(f"transition batch lacks {k!r}")
        self.ptr = int((self.ptr + t) % self.capacity)
        self.size = min(self.capacity, self.size + t)
        return idx

    def sample_indices(self, batch_size: int, generator: torch.Generator) -> torch.Tensor:
        return torch.randint(0, self.size, (batch_size,), generator=generator)

    def refresh_next_values(self, value_fn: Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor],
                            indices: torch.Tensor | None = None, chunk: int = 4096) -> None:
        """next_value[i] = value_fn(next_robot, next_humans, next_mask) for ``indices`` (all
        stored transitions by default), in chunks, without gradients."""
        if indices is None:
            indices = torch.arange(self.size)
        with torch.no_grad():
            for i in range(0, len(indices), chunk):
                j = indices[i : i + chunk]
                self.next_value[j] = value_fn(self.next_robot[j], self.next_humans[j], self.next_mask[j])

    def state_dict(self) -> dict:
        s = self.size
        # stored in write order 0..size-1 (the buffer's own layout) plus the pointer
        return {**{k: getattr(self, k)[:s].clone() for k in FIELDS}, "ptr": self.ptr, "size": s,
                "capacity": self.capacity, "slots": self.slots}

    def load_state_dict(self, d: dict) -> None:
        if int(d["capacity"]) != self.capacity or int(d["slots"]) != self.slots:
            raise ValueError(f"memory shape mismatch: checkpoint ({d['capacity']}, {d['slots']}) "
                             f"vs ({self.capacity}, {self.slots})")
        s = int(d["size"])
        for k in FIELDS:
            getattr(self, k)[:s] = d[k]
        self.ptr, self.size = int(d["ptr"]), s
