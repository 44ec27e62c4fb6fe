"""From a name to a policy: the one place that turns "method / checkpoint path / pretrained name +
training seed" into a ready policy for an env's spaces.

:class:`PolicySpec` is the picklable description (what a worker process or a Ray task receives);
:func:`resolve_policy` builds the policy. Every policy is built for the observation space of the env
it will act in, so a learned policy loads for any crowd size (its networks take any number of
humans).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

__all__ = ["PolicySpec", "resolve_policy", "row_name", "PLANNING_SETTINGS"]

#: Settings of the planning policies that a spec may change at test time.
PLANNING_SETTINGS = ("depth", "width")


@dataclass(frozen=True)
class PolicySpec:
    """One policy to evaluate, as data.

    method: a name of ``rgl_agent.POLICY_NAMES`` (the row's method). checkpoint: a policy file
    saved by ``policy.save`` (or a trainer's ``best.safetensors``); None: the shipped checkpoint of
    ``train_seed`` (ORCA needs none). train_seed: the training seed of a shipped checkpoint (None:
    the lowest shipped), or the label of a checkpoint's training seed in tables. label: the row
    label (defaults to the method). policy_kwargs: ``safety_margin`` (m) for ORCA; ``depth`` and
    ``width`` for the planning policies. env_overrides: env settings this method needs (ORCA runs
    with continuous actions: it is a velocity controller). factory: instead of a method, any
    module-level ``env -> policy`` callable whose policy has SB3's ``predict``. variant: what the
    checkpoint was trained on (``rgl_agent.pretrained.VARIANTS``): picks the shipped files of that
    variant (a ``checkpoint`` file is only labelled by it), names the row (``"rgl-linear
    (generalist)"``) and adds the variant's env settings (``VARIANT_ENV``, e.g. a unicycle robot)
    under ``env_overrides``.
    """

    method: str
    checkpoint: str | None = None
    train_seed: int | None = None
    label: str = ""
    policy_kwargs: Mapping[str, Any] = field(default_factory=dict)
    env_overrides: Mapping[str, Any] = field(default_factory=dict)
    factory: Callable[[Any], Any] | None = None
    variant: str = "specialist"

    def __post_init__(self) -> None:
        from ..pretrained import DEFAULT_VARIANT, VARIANT_ENV, check_variant

        check_variant(self.variant)
        if self.variant != DEFAULT_VARIANT and self.method == "orca":
            raise ValueError(f"orca has no trained variants (it has no weights); got variant={self.variant!r}")
        # frozen: the variant's robot joins the env settings once, the spec's own overrides on top
        object.__setattr__(self, "env_overrides", {**VARIANT_ENV[self.variant], **dict(self.env_overrides)})

    @property
    def row(self) -> str:
        return self.label or row_name(self.method, self.variant)

    def build(self, env) -> Any:
        """The policy for ``env`` (a ``CrowdNavEnv``), in evaluation mode. A policy trained for
        another robot kinematics than ``env``'s -> ValueError."""
        if self.factory is not None:
            return self.factory(env)
        policy = resolve_policy(self.checkpoint if self.checkpoint is not None else self.method,
                                seed=None if self.checkpoint is not None else self.train_seed,
                                observation_space=env.observation_space, expect_method=self.method,
                                config=env.config if self.method == "orca" else None,
                                variant=self.variant if self.checkpoint is None else "specialist",
                                **dict(self.policy_kwargs))
        trained = getattr(getattr(policy, "config", None), "kinematics", None)
        if trained is not None and trained != env.config.kinematics:
            source = self.checkpoint or f"{self.method} ({self.variant})"
            raise ValueError(f"{source} steers a {trained} robot, but the env's kinematics is "
                             f"{env.config.kinematics!r}: give the spec env_overrides={{'kinematics': {trained!r}}} "
                             f"(or the variant it was trained as)")
        return policy


def row_name(method: str, variant: str = "specialist") -> str:
    """A table row's key: the method, with the variant in brackets unless it is the specialist."""
    return method if variant == "specialist" else f"{method} ({variant})"


def resolve_policy(source: str | os.PathLike, *, seed: int | None = None, observation_space=None,
                   expect_method: str | None = None, untrained: bool = False, config=None, device: str = "cpu",
                   variant: str = "specialist", **settings: Any):
    """A policy in evaluation mode from ``source``:

    - a path to a policy file (``seed`` must be None; ``expect_method``: refuse a file holding
      another method), or to an SB3 model zip of ``crowdnav-train --algo`` (SB3 unpickles parts of
      it: only your own files);
    - ``"orca"`` (no weights; ``safety_margin`` in ``settings``, default 0, a continuous controller);
    - a learned method name: its shipped checkpoint of ``variant`` and training seed ``seed``
      (None: the lowest shipped), or with ``untrained`` fresh weights drawn from ``seed`` (for
      trying tools out).

    ``observation_space``: the Dict space of the env the policy will act in (any human count);
    None keeps the policy's own. ``config``: the env settings of ORCA or of an untrained policy
    (default: the benchmark's; ORCA's default: the benchmark's with continuous actions).
    ``settings``: ``depth`` / ``width`` of a planning policy. Raises ValueError for an unknown name
    or a bad setting and FileNotFoundError for a missing file or checkpoint.
    """
    import rgl_agent

    settings = dict(settings)
    planning = {k: settings.pop(k) for k in PLANNING_SETTINGS if k in settings}
    from ..pretrained import DEFAULT_VARIANT, PRETRAINED_NAMES, SB3_NAMES, check_variant

    source_str = os.fspath(source)
    check_variant(variant)
    if variant != DEFAULT_VARIANT and (untrained or source_str not in PRETRAINED_NAMES or source_str == "orca"):
        raise ValueError(f"variant {variant!r} picks a shipped checkpoint of a learned method, not {source_str!r}"
                         + (" untrained" if untrained else ""))
    is_path = isinstance(source, os.PathLike) or source_str not in PRETRAINED_NAMES
    if is_path:
        if source_str.endswith(".safetensors") or os.sep in source_str or Path(source_str).exists():
            if seed is not None:
                raise ValueError(f"a training seed ({seed}) applies to shipped checkpoints, "
                                 f"not to the file {source_str}")
            if untrained:
                raise ValueError(f"untrained applies to a method name, not to the file {source_str}")
            path = Path(source_str)
            if not path.is_file():
                raise FileNotFoundError(f"policy file {source_str} does not exist")
            if path.suffix == ".zip":  # an SB3 model zip (crowdnav-train --algo's model.zip; SB3 unpickles it)
                from ..sb3.policy import load_sb3_policy

                policy = load_sb3_policy(path, device=device)
                policy.method = expect_method or policy.method
            elif expect_method in SB3_NAMES:  # shipped-format weights of an SB3-trained method
                from ..sb3.policy import load_sb3_weights

                policy = load_sb3_weights(path, method=expect_method, device=device,
                                          observation_space=observation_space)
            else:
                policy = rgl_agent.load_policy(path, device=device, observation_space=observation_space)
            if expect_method is not None and policy.method != expect_method and path.suffix != ".zip":
                raise ValueError(f"{source_str} holds a {policy.method!r} policy, not {expect_method!r}")
        else:
            raise ValueError(f"unknown method {source_str!r}; valid are {list(PRETRAINED_NAMES)} or a policy file path")
    elif source_str in SB3_NAMES and untrained:
        raise ValueError(f"untrained applies to this package's methods, not to the SB3-trained {source_str!r}")
    elif source_str == "orca" or untrained:
        if source_str == "orca" and seed is not None:
            raise ValueError(f"orca has no training seeds (it has no weights), got seed {seed!r}")
        from crowdnav_env import CrowdNavConfig
        from crowdnav_env.gym_env import make_action_space
        from crowdnav_env.observation import observation_slots
        from crowdnav_env.observation import observation_space as make_observation_space

        default = CrowdNavConfig(action_type="continuous") if source_str == "orca" else CrowdNavConfig()
        cfg = config if config is not None else default
        space = observation_space or make_observation_space(cfg, observation_slots(cfg.human_num, cfg.robot_num))
        if source_str == "orca":
            kwargs = {"safety_margin": settings.pop("safety_margin", 0.0)}
        else:
            kwargs = {"seed": 0 if seed is None else seed}
        policy = rgl_agent.make_policy(source_str, space, make_action_space(cfg), config=cfg, **kwargs).to(device)
    else:
        policy = rgl_agent.load_pretrained(source_str, seed=seed, device=device, observation_space=observation_space,
                                           variant=variant)
    if settings:
        raise ValueError(f"unknown policy setting(s) {sorted(settings)} for {source_str!r}; valid are "
                         f"{['safety_margin'] if source_str == 'orca' else list(PLANNING_SETTINGS)}")
    if planning:
        if not hasattr(policy, "set_planning"):
            raise ValueError(f"{source_str!r} does not plan: depth / width do not apply")
        policy.set_planning(**planning)
    policy.set_training_mode(False)
    return policy
