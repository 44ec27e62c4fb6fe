"""Replay memory as preallocated torch tensors (no Python object per transition).

A transition is (s, r, s', done) in the world-frame observation layout: robot (9,), humans
(N, 5), mask (N,) for s and s', plus ``mc_value`` (the Monte-Carlo return from s, used by
imitation learning) and ``next_value``: V_target(s') cached for the current target network
(:meth:`ReplayMemory.refresh_next_values` recomputes it when the target network is copied;
between copies the target network is fixed, so the cache equals computing it per minibatch).

In worlds with static obstacles (``obstacle_slots`` > 0) a transition also holds the observation's
``obstacles`` (O, 4) and ``obstacle_mask`` (O,). They are fixed for an episode, so s and s' share
them (one copy per transition).
"""

from __future__ import annotations

from typing import Callable

import torch

__all__ = ["ReplayMemory", "td_targets"]

FIELDS = ("robot", "humans", "mask", "reward", "done", "next_robot", "next_humans", "next_mask", "mc_value",
          "next_value")
#: The fields a memory of a world with obstacles adds.
OBSTACLE_FIELDS = ("obstacles", "obstacle_mask")


def td_targets(reward: torch.Tensor, next_value: torch.Tensor, done: torch.Tensor, gamma: float) -> torch.Tensor:
    """r + gamma * V_target(s') * (1 - done): the bootstrap is masked at terminal transitions
    (success or collision); a truncated (timeout) transition is not terminal and bootstraps."""
    return reward + gamma * next_value * (1.0 - done.to(reward.dtype))


class ReplayMemory:
    """Circular buffer of ``capacity`` transitions with ``slots`` human rows and ``obstacle_slots``
    obstacle-edge rows (0: a world without obstacles, no obstacle fields) each."""

    def __init__(self, capacity: int, slots: int, obstacle_slots: int = 0) -> None:
        self.capacity, self.slots, self.obstacle_slots = int(capacity), int(slots), int(obstacle_slots)
        c, n = self.capacity, self.slots
        self.fields = FIELDS + (OBSTACLE_FIELDS if self.obstacle_slots else ())
        if self.obstacle_slots:
            self.obstacles = torch.zeros(c, self.obstacle_slots, 4)
            self.obstacle_mask = torch.zeros(c, self.obstacle_slots)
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
        for k in self.fields:
            if k in batch:
                getattr(self, k)[idx] = batch[k].to(getattr(self, k).dtype)
            elif k not in ("next_value",):
                raise KeyError(f"transition batch lacks {k!r}")
        self.ptr = int((self.ptr + t) % self.capacity)
        self.size = min(self.capacity, self.size + t)
        return idx

    def sample_indices(self, batch_size: int, generator: torch.Generator) -> torch.Tensor:
        return torch.randint(0, self.size, (batch_size,), generator=generator)

    def obstacles_of(self, idx: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor] | None:
        """(obstacles (..., O, 4), obstacle_mask (..., O)) of memory rows ``idx`` (any shape), or None
        in a memory without obstacles."""
        return (self.obstacles[idx], self.obstacle_mask[idx]) if self.obstacle_slots else None

    def refresh_next_values(self, value_fn: Callable[..., torch.Tensor],
                            indices: torch.Tensor | None = None, chunk: int = 4096) -> None:
        """next_value[i] = value_fn(next_robot, next_humans, next_mask) (with ``obstacles``,
        ``obstacle_mask`` as two more arguments in a memory with obstacles) for ``indices`` (all
        stored transitions by default), in chunks, without gradients."""
        if indices is None:
            indices = torch.arange(self.size)
        with torch.no_grad():
            for i in range(0, len(indices), chunk):
                j = indices[i : i + chunk]
                args = (self.next_robot[j], self.next_humans[j], self.next_mask[j])
                obstacles = self.obstacles_of(j)
                self.next_value[j] = value_fn(*args) if obstacles is None else value_fn(*args, *obstacles)

    def state_dict(self) -> dict:
        s = self.size
        # stored in write order 0..size-1 (the buffer's own layout) plus the pointer
        extra = {"obstacle_slots": self.obstacle_slots} if self.obstacle_slots else {}
        return {**{k: getattr(self, k)[:s].clone() for k in self.fields}, "ptr": self.ptr, "size": s,
                "capacity": self.capacity, "slots": self.slots, **extra}

    def load_state_dict(self, d: dict) -> None:
        shape = (int(d["capacity"]), int(d["slots"]), int(d.get("obstacle_slots", 0)))
        if shape != (self.capacity, self.slots, self.obstacle_slots):
            raise ValueError(f"memory shape mismatch (capacity, slots, obstacle_slots): checkpoint {shape} "
                             f"vs {(self.capacity, self.slots, self.obstacle_slots)}")
        s = int(d["size"])
        for k in self.fields:
            getattr(self, k)[:s] = d[k]
        self.ptr, self.size = int(d["ptr"]), s
