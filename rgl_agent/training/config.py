"""The training settings: one typed, frozen, validated dataclass saved as JSON next to every run.

Defaults are the paper's schedule (RGL's code where the paper is silent; see docs/training.md).
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from crowdnav_env import CrowdNavConfig

from ..nets import DEFAULT_OBSTACLE_RANGE, GRAPH_INITS, check_obstacle_options
from ..policies import MOTION_FRAMES, VALUE_FRAMES
from .worlds import WorldsError, normalize_worlds

__all__ = ["TrainConfig", "METHODS", "TrainConfigError"]

#: The learned methods this package trains (``rgl_agent.POLICY_NAMES`` minus ``orca``).
METHODS = ("lm-sarl-linear", "rgl-linear", "mp-rgl-onestep", "mp-rgl-multistep", "mp-rgl-rc")
#: The frames a method reads when ``value_frame`` / ``motion_frame`` are left None.
_OWN_FRAME = {"mp-rgl-rc": "robot-centric"}


class TrainConfigError(ValueError):
    """A training setting is invalid; the message names it."""


@dataclass(frozen=True)
class TrainConfig:
    """Every hyperparameter of one training run (Algorithm 1). Episodes count env episodes.

    method: one of :data:`METHODS`. seed: seeds the networks, episode seeds, exploration and
    minibatch sampling (same seed + settings -> same run).
    il_*: imitation learning from the ORCA demonstrator (``il_safety_margin`` m added to every
    radius; demonstrations in a continuous-action env, ORCA's command is velocity / v_pref); only
    episodes that end in success or collision are kept; value targets are Monte-Carlo returns
    discounted by ``env.gamma_step`` per step; ``il_epochs`` passes over the demonstrations in
    minibatches of ``batch_size``.
    rl_*: epsilon-greedy over the 81 actions, epsilon linear from ``epsilon_start`` to
    ``epsilon_end`` over the first ``epsilon_decay_episodes`` RL episodes; replay memory of
    ``memory_capacity`` transitions (the demonstrations are its first contents); after each
    episode ``train_batches`` minibatches of ``batch_size``; TD target r + gamma_step V_target(s')
    with the bootstrap masked at terminal transitions; the target network is copied every
    ``target_update_interval`` RL episodes.
    val_interval: validation on the 100 validation seeds every this many RL episodes (and after
    IL); the checkpoint with the best validation average return is kept.
    num_envs: episodes collected at once, the planner batched across them (the policy is
    updated after each round of ``num_envs`` episodes, ``train_batches`` per episode).
    async_collection: RL episodes are collected by a second process (:mod:`.collector`) while the
    previous round's updates run, so both cores work; the episodes of round k+1 then act with the
    weights from before round k's updates (a one-round lag). False: each round is collected in
    this process with the current weights, then its updates run.
    checkpoint_interval: RL episodes between resumable checkpoints.
    planning_depth / planning_width: None = the method's own (d, w) (multistep: 2, 2).
    fused_update: the updates compute their gradients by hand, without autograd (same function,
    fewer ops): MP-RGL and RGL-Linear run the relational graph(s) (MP-RGL's f_V and f_P stacked in
    one pass, :mod:`rgl_agent.training.fused`), LM-SARL its value network
    (:mod:`rgl_agent.training.sarl_grad`). False: autograd on the eager networks.
    compile_update: the hand-written update (``fused_update``) runs through ``torch.compile``
    (inductor, CPU: needs a C++ compiler), for minibatches of ``batch_size`` (a smaller last IL
    minibatch runs eagerly): fused elementwise kernels, fewer ops; equal to the eager update to
    float32 rounding, not bit for bit. It compiles once per process (tens of seconds; a compile
    failure warns and the run goes on eagerly). False (the default): eager.
    bucket_update: the hand-written update of MP-RGL and RGL-Linear (``fused_update``) splits a
    minibatch whose states use fewer human or obstacle-node slots than its padding (a mix of
    ``worlds``) into a few shape buckets, each computed at its own size
    (:mod:`rgl_agent.training.buckets`): the same losses and gradients as the padded minibatch up to
    the order of the float sums. A minibatch of one shape (a single world) runs the padded update
    unchanged, bit for bit. True (the default); False: every minibatch padded (the update before).
    mask_terminal: the planner drops the bootstrap after a predicted collision or success
    (consistent with the done-masked TD target).
    store_last_transition: False reproduces a bug of RGL's code for ablations: the last transition
    of every episode (the one carrying the +1 or -0.25, or a timeout's last step) is never put in
    the replay memory, in IL or RL, so no stored transition is terminal; IL's Monte-Carlo targets
    of the earlier steps still include the final reward. True (the fix, the default) stores it
    with its bootstrap masked.
    rl_store_timeouts: True (the default) puts every RL episode in the replay memory, timeouts
    included (their last step is a truncation: its bootstrap stays). False reproduces RGL's and
    CrowdNav's explorer, which stores only RL episodes that end in success or collision; an
    ablation setting. (IL always keeps only those.)
    graph_init: how the relational graphs' W_a and W(l) are drawn at the start of a run (MP-RGL's
    f_V and f_P, RGL-Linear's value graph; ignored by LM-SARL): ``xavier`` (the default) or
    ``normal`` (standard normal, RGL's code), see :data:`rgl_agent.nets.GRAPH_INITS`.
    value_frame: MP-RGL only: what f_V reads, ``world`` (the paper's raw world-frame states) or
    ``robot-centric`` (RGL-Linear's value network), see :data:`rgl_agent.policies.VALUE_FRAMES`.
    motion_frame: MP-RGL only: what f_P reads and predicts in, ``world`` or ``robot-centric``
    (:class:`rgl_agent.nets.RobotCentricMotionNetwork`; its motion loss compares the prediction
    with the true next human states expressed in the same robot-centric frame), see
    :data:`rgl_agent.policies.MOTION_FRAMES`. Both: None (the default) is the method's own frame,
    ``robot-centric`` for ``mp-rgl-rc`` (which allows no other) and ``world`` for every other
    method, and is replaced by it at construction (the saved config names the frame).
    worlds: train on a mix of worlds instead of ``env`` alone: ``((weight, settings), ...)``, each
    ``settings`` a dict of CrowdNavConfig fields laid over ``env`` (optionally ``"env_id"``, a
    registered id whose settings come first), e.g. ``((1.0, {"env_id": "CrowdCorridor-v0"}),
    (2.0, {"human_num": 10}))``. Every world keeps ``env``'s robot and action setup. Each
    training episode's world is drawn (probability proportional to weight) from its episode seed;
    validation episode i plays world i % len(worlds); observations are padded to the largest human
    and obstacle counts of the mix (:mod:`rgl_agent.training.worlds`). Empty (the default): ``env``.
    obstacle_nodes: RGL-Linear and the MP-RGL methods: the value network's relational graph gets
    obstacle-edge nodes (:class:`rgl_agent.nets.MPRGLValueNetwork`; docs/agents.md, "Obstacle nodes"),
    edges within ``obstacle_range`` m of the robot (centre to the edge's nearest point) joining the
    graph; False (the default) is the paper's network. The fused update covers obstacle nodes
    (``fused_update`` and ``compile_update`` apply as without them). In worlds with obstacles the
    replay memory stores each transition's obstacle edges whatever this setting.
    """

    method: str = "mp-rgl-multistep"
    seed: int = 0
    # imitation learning
    il_episodes: int = 2000
    il_epochs: int = 50
    il_lr: float = 1e-3
    il_safety_margin: float = 0.15
    # reinforcement learning
    rl_episodes: int = 10000
    rl_lr: float = 1e-3
    epsilon_start: float = 0.5
    epsilon_end: float = 0.1
    epsilon_decay_episodes: int = 4000
    memory_capacity: int = 100_000
    train_batches: int = 100
    batch_size: int = 100
    target_update_interval: int = 1000
    # validation and bookkeeping
    val_interval: int = 1000
    val_episodes: int = 100
    num_envs: int = 4
    async_collection: bool = True
    checkpoint_interval: int = 100
    torch_threads: int = 1
    # planning
    planning_depth: int | None = None
    planning_width: int | None = None
    mask_terminal: bool = True
    store_last_transition: bool = True
    rl_store_timeouts: bool = True
    motion_loss_weight: float = 1.0
    fused_update: bool = True
    compile_update: bool = False
    bucket_update: bool = True
    graph_init: str = "xavier"
    value_frame: str | None = None
    motion_frame: str | None = None
    obstacle_nodes: bool = False
    obstacle_range: float = DEFAULT_OBSTACLE_RANGE
    env: CrowdNavConfig = field(default_factory=CrowdNavConfig)
    worlds: tuple = ()

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise TrainConfigError(f"method must be one of {list(METHODS)}, got {self.method!r}")
        ints = {
            "seed": 0, "il_episodes": 0, "il_epochs": 0, "rl_episodes": 0, "epsilon_decay_episodes": 1,
            "memory_capacity": 1, "train_batches": 0, "batch_size": 1, "target_update_interval": 1,
            "val_interval": 1, "val_episodes": 0, "num_envs": 1, "checkpoint_interval": 1, "torch_threads": 1,
        }
        for name, lo in ints.items():
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise TrainConfigError(f"{name} must be an integer >= {lo}, got {v!r}")
        for name in ("il_lr", "rl_lr"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise TrainConfigError(f"{name} must be a finite number > 0, got {v!r}")
        for name in ("epsilon_start", "epsilon_end"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v <= 1:
                raise TrainConfigError(f"{name} must be a number in [0, 1], got {v!r}")
        if not (isinstance(self.il_safety_margin, (int, float)) and self.il_safety_margin >= 0):
            raise TrainConfigError(f"il_safety_margin must be a number >= 0, got {self.il_safety_margin!r}")
        if not (isinstance(self.motion_loss_weight, (int, float)) and self.motion_loss_weight >= 0):
            raise TrainConfigError(f"motion_loss_weight must be a number >= 0, got {self.motion_loss_weight!r}")
        for name in ("planning_depth", "planning_width"):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 1):
                raise TrainConfigError(f"{name} must be None or an integer >= 1, got {v!r}")
        if not isinstance(self.fused_update, bool):
            raise TrainConfigError(f"fused_update must be True or False, got {self.fused_update!r}")
        if not isinstance(self.compile_update, bool):
            raise TrainConfigError(f"compile_update must be True or False, got {self.compile_update!r}")
        if not isinstance(self.bucket_update, bool):
            raise TrainConfigError(f"bucket_update must be True or False, got {self.bucket_update!r}")
        if self.compile_update and not self.fused_update:
            raise TrainConfigError("compile_update=True compiles the hand-written update: it needs fused_update=True, "
                                   "got fused_update=False")
        if not isinstance(self.async_collection, bool):
            raise TrainConfigError(f"async_collection must be True or False, got {self.async_collection!r}")
        for name in ("mask_terminal", "store_last_transition", "rl_store_timeouts"):
            if not isinstance(getattr(self, name), bool):
                raise TrainConfigError(f"{name} must be True or False, got {getattr(self, name)!r}")
        if self.graph_init not in GRAPH_INITS:
            raise TrainConfigError(f"graph_init must be one of {list(GRAPH_INITS)}, got {self.graph_init!r}")
        own = _OWN_FRAME.get(self.method, "world")
        for name, valid in (("value_frame", VALUE_FRAMES), ("motion_frame", MOTION_FRAMES)):
            v = getattr(self, name)
            if v is None:
                object.__setattr__(self, name, own)  # frozen: the method's own frame, resolved once here
                continue
            if v not in valid:
                raise TrainConfigError(f"{name} must be one of {list(valid)} or None, got {v!r}")
            if v != "world" and not self.method.startswith("mp-rgl"):
                raise TrainConfigError(f"{name} {v!r} applies to the mp-rgl methods only, not {self.method!r}")
            if v != own and self.method in _OWN_FRAME:
                raise TrainConfigError(f"{self.method} reads the {own} frame in both networks: {name} must be "
                                       f"{own!r} or None, got {v!r}")
        try:
            check_obstacle_options(self.obstacle_nodes, self.obstacle_range)
        except ValueError as e:
            raise TrainConfigError(str(e)) from None
        if self.obstacle_nodes and self.method == "lm-sarl-linear":
            raise TrainConfigError("obstacle_nodes applies to rgl-linear and the mp-rgl methods, not 'lm-sarl-linear'")
        if not isinstance(self.env, CrowdNavConfig):
            raise TrainConfigError(f"env must be a crowdnav_env.CrowdNavConfig, got {type(self.env).__name__}")
        if self.env.action_type != "discrete":
            raise TrainConfigError("env.action_type must be 'discrete' (the learned policies act over the 81 actions)")
        try:  # frozen: the validated, read-only copy of the mix
            object.__setattr__(self, "worlds", normalize_worlds(self.worlds, self.env))
        except WorldsError as e:
            raise TrainConfigError(str(e)) from None

    # ------------------------------------------------------------------ derived
    def epsilon(self, rl_episode: int) -> float:
        """Exploration rate of RL episode ``rl_episode`` (0-based)."""
        frac = min(1.0, rl_episode / self.epsilon_decay_episodes)
        return self.epsilon_start + (self.epsilon_end - self.epsilon_start) * frac

    # ------------------------------------------------------------------ (de)serialisation
    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(dataclasses.replace(self, worlds=()))
        d["env"] = self.env.to_dict()
        d["worlds"] = [[w, dict(s)] for w, s in self.worlds]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "TrainConfig":
        valid = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - valid)
        if unknown:
            raise TrainConfigError(f"unknown training setting(s) {unknown}; valid are {sorted(valid)}")
        d = dict(d)
        if "env" in d and not isinstance(d["env"], CrowdNavConfig):
            d["env"] = CrowdNavConfig.from_kwargs(**d["env"])
        return cls(**d)

    def replace(self, **changes: Any) -> "TrainConfig":
        return dataclasses.replace(self, **changes)

    def save(self, path: str | Path) -> None:
        from .checkpoint import atomic_write_text

        atomic_write_text(Path(path), json.dumps(self.to_dict(), indent=2, sort_keys=True) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> "TrainConfig":
        return cls.from_dict(json.loads(Path(path).read_text()))
