"""``crowdnav-render``: episode videos, trajectory plots and value heatmaps of a policy.

Examples::

    crowdnav-render --method mp-rgl-multistep --seed 1017 --out episode.mp4
    crowdnav-render --method mp-rgl-multistep --seed 1017 --kind trajectory --out traj.png
    crowdnav-render --method mp-rgl-multistep --seed 1017 --kind heatmap --step 8 --depths 1 2 --out values.png

Planning policies come from the shipped checkpoints (``rgl_agent.load_pretrained``), from a
file saved by ``policy.save`` (``--checkpoint``), or, for trying the tool out, with untrained
weights (``--untrained``). ``orca`` needs no weights. The same functions are importable:
:func:`load_for_render`, :func:`render_episode`, :func:`render_heatmap`.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path
from typing import Sequence

import numpy as np

from crowdnav_env import ENV_IDS, CrowdNavConfig
from crowdnav_env.atomic import atomic_write
from crowdnav_env.gym_env import CrowdNavEnv
from crowdnav_env.kinematics import N_ACTIONS

from ..cli_common import ArgumentParser, CLIError, existing_file, int_at_least, run, writable_file
from .episode import Episode, plot_trajectory, run_episode
from .frames import VALUE_KINDS, FrameRenderer, decision_figure
from .overlays import Explanation
from .video import VIDEO_SUFFIXES, save_video

__all__ = ["main", "build_parser", "load_for_render", "make_env_for", "render_episode", "render_heatmap",
           "decision_values", "CheckpointError", "KINDS"]

KINDS = ("video", "trajectory", "heatmap")


class CheckpointError(FileNotFoundError):
    """No weights for the requested policy; the message says what to do."""


def make_env_for(config: CrowdNavConfig) -> CrowdNavEnv:
    """The single-robot Gymnasium env with ``config``'s settings."""
    kwargs = {k: v for k, v in config.to_dict().items() if k != "robot_num"}
    return CrowdNavEnv(**kwargs)


def load_for_render(method: str, checkpoint: str | None = None, untrained: bool = False, train_seed: int | None = None,
                    env_id: str | None = None, policy_seed: int = 0):
    """(policy, env) for ``method``, resolved by :func:`rgl_agent.evaluation.resolve_policy`:
    ``orca`` (no weights, the benchmark's continuous controller); a planning policy from
    ``checkpoint``, with ``untrained`` weights (seeded by ``policy_seed``), or else from the shipped
    checkpoint of ``train_seed`` (:class:`CheckpointError` when there is none). The env has the
    policy's settings, with ``env_id``'s scenario if given."""
    from rgl_agent import POLICY_NAMES

    from ..evaluation import resolve_policy

    if method not in POLICY_NAMES:
        raise ValueError(f"unknown method {method!r}; valid are {list(POLICY_NAMES)}")
    if env_id is not None and env_id not in ENV_IDS:
        raise ValueError(f"unknown env {env_id!r}; valid are {list(ENV_IDS)}")
    scenario = {} if env_id is None else ENV_IDS[env_id]
    if checkpoint is not None:
        policy = resolve_policy(checkpoint, expect_method=method)
    elif method == "orca":
        policy = resolve_policy("orca")
    elif untrained:
        policy = resolve_policy(method, untrained=True, seed=policy_seed)
    else:
        try:
            policy = resolve_policy(method, seed=train_seed)
        except FileNotFoundError as exc:
            which = f"{method!r}" + ("" if train_seed is None else f" (training seed {train_seed})")
            raise CheckpointError(f"no shipped checkpoint for {which}: {exc}; "
                                  "pass --checkpoint PATH or --untrained") from exc
    config = policy.config.replace(**scenario) if scenario else policy.config
    return policy, make_env_for(config)


def decision_values(policy, observation: dict, depth: int) -> tuple[np.ndarray, int]:
    """Values of all 81 first actions at planning depth ``depth`` and the action they choose:
    depth 1, the one-step scores R + gamma V(s'); depth d > 1, R + gamma V^d(s') with every first
    action expanded (width 81 at every level, so no cell is blank: the exact d-step values; a depth
    d costs about 81 ** (d - 1) value evaluations, cheap for d = 2)."""
    r = policy.plan(observation, depth=depth, width=N_ACTIONS)
    values = r.action_values if depth == 1 else r.planned_values
    return values[0].cpu().numpy().astype(np.float64), int(r.action[0])


def episode_frames(episode: Episode, renderer: FrameRenderer, hold: int = 4) -> list[np.ndarray]:
    """One frame per decision (scene + overlays), then the final scene ``hold`` times."""
    frames = [renderer.draw(s, e) for s, e in zip(episode.scenes, episode.explanations)]
    end = renderer.draw(episode.scenes[-1], None, note=f"episode end: {episode.outcome}")
    return frames + [end] * max(1, hold)


def render_episode(policy, env, seed: int | None, out: str | Path, kind: str = "video", size: int = 480,
                   overlays: bool = True, values: str = "action", every: int = 4, max_steps: int | None = None,
                   fps: float | None = None, gif_fallback: bool = False, relation_key: str = "relation") -> Path:
    """Run one episode and write it as a video (``kind="video"``, .mp4 or .gif) or a trajectory
    plot (``kind="trajectory"``, any image suffix matplotlib writes). Returns the path written."""
    out = Path(out)
    if kind not in ("video", "trajectory"):
        raise ValueError(f"kind must be 'video' or 'trajectory' here (heatmap: render_heatmap), got {kind!r}")
    if kind == "video" and out.suffix.lower() not in VIDEO_SUFFIXES:
        raise ValueError(f"a video must be written to one of {VIDEO_SUFFIXES}, got {out.name!r}")
    explainable = overlays and callable(getattr(policy, "explain", None))
    episode = run_episode(env, policy, seed, explain=explainable and kind == "video", max_steps=max_steps)
    config = env.unwrapped.config
    if kind == "trajectory":
        fig = plot_trajectory(episode, config, every=every, title=f"{policy.method}, seed {seed}: {episode.outcome} "
                              f"at t = {episode.scenes[-1].time:.2f} s (labels: time in s)")
        _save_figure(fig, out)
        return out
    renderer = FrameRenderer(config, size=size, heatmap=explainable, relation=explainable, attention=explainable,
                             predictions=explainable, values=values, relation_key=relation_key)
    frames = episode_frames(episode, renderer)
    return save_video(frames, out, fps=fps or round(1.0 / config.time_step), gif_fallback=gif_fallback)


def render_heatmap(policy, env, seed: int | None, out: str | Path, step: int = 0, depths: Sequence[int] | None = None,
                   values: str = "action", size: int = 400, shared_scale: bool = False,
                   zoom: float | None = None) -> Path:
    """A figure of the decision at ``step`` of the episode from ``seed``: the scene with the
    overlays and the value heatmap(s): with ``depths``, one per depth (:func:`decision_values`);
    else the policy's own decision (its ``explain()`` values, ``values`` as in FrameRenderer).
    ``zoom``: half-width in m of the scene view around the robot (default: the whole scenario)."""
    if not callable(getattr(policy, "plan", None)):
        raise ValueError(f"a value heatmap needs a planning policy; {policy.method!r} has no action values")
    episode = run_episode(env, policy, seed, explain=False, max_steps=step)
    if len(episode.scenes) <= step:
        raise ValueError(f"the episode from seed {seed} ended after {len(episode.scenes) - 1} steps, "
                         f"before step {step}")
    obs, scene = episode.observations[step], episode.scenes[step]
    explanation = Explanation.from_explain(policy.explain(obs))
    if depths:
        heatmaps = []
        for d in depths:
            v, a = decision_values(policy, obs, int(d))
            heatmaps.append((f"d = {d}" + ("" if d == 1 else ", all first actions expanded"), v, a))
    else:
        if values not in VALUE_KINDS:
            raise ValueError(f"values must be one of {VALUE_KINDS}, got {values!r}")
        v = (explanation.planned_values if values == "planned" and explanation.planned_values is not None
             else explanation.action_values)
        heatmaps = [(f"{policy.method} (d = {policy.depth}, w = {policy.width})", v, explanation.action)]
    fig, _ = decision_figure(scene, explanation, env.unwrapped.config, heatmaps, size=size, shared_scale=shared_scale,
                             zoom=zoom)
    fig.suptitle(f"{policy.method}, seed {seed}, t = {scene.time:.2f} s: the values of the 81 actions "
                 f"(red star: the action each depth chooses)", fontsize=10, y=0.97)
    out = Path(out)
    _save_figure(fig, out)
    return out


def _save_figure(fig, out: Path) -> None:
    """``fig`` to ``out`` atomically, in the format its suffix names."""
    fmt = out.suffix.lstrip(".").lower() or "png"
    atomic_write(out, lambda f: fig.savefig(f, format=fmt))


def build_parser() -> argparse.ArgumentParser:
    from rgl_agent import POLICY_NAMES

    parts = __doc__.split("\n\n")
    p = ArgumentParser(prog="crowdnav-render", description=parts[0].replace("``", ""),
                                epilog=(parts[1] + "\n" + parts[2]).replace("::", ":"),
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--method", required=True, choices=POLICY_NAMES, help="the policy to run")
    p.add_argument("--seed", type=int_at_least(0), default=0, help="episode seed (env.reset(seed=...)); default 0")
    p.add_argument("--out", required=True, help="output file: .mp4 / .gif for videos, .png / .pdf / .svg for plots")
    p.add_argument("--kind", choices=KINDS, default=None,
                   help="video, trajectory or heatmap (default: video for .mp4/.gif, else trajectory)")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--checkpoint", default=None,
                     help="a policy file saved by policy.save (instead of the shipped one)")
    src.add_argument("--untrained", action="store_true", help="untrained weights (to try the tool; not a real policy)")
    p.add_argument("--train-seed", type=int_at_least(0), default=None,
                   help="which shipped checkpoint (load_pretrained's seed)")
    p.add_argument("--env", default=None, choices=list(ENV_IDS), help="scenario (default: the policy's own)")
    p.add_argument("--size", type=int_at_least(64), default=480, help="frame height in pixels (videos)")
    p.add_argument("--fps", type=float, default=None, help="frames per second (default 1 / time_step)")
    p.add_argument("--values", choices=VALUE_KINDS, default="action",
                   help="heatmap values: one-step scores of all actions, or d-step values of the expanded ones")
    p.add_argument("--relation", choices=("relation", "motion_relation"), default="relation",
                   help="which relation matrix to draw: the value network's, or MP-RGL's motion network's")
    p.add_argument("--no-overlays", action="store_true", help="the scene only")
    p.add_argument("--every", type=int_at_least(1), default=4, help="trajectory: draw positions every this many steps")
    p.add_argument("--step", type=int_at_least(0), default=0, help="heatmap: the decision at this step of the episode")
    p.add_argument("--depths", type=int_at_least(1), nargs="+", default=None,
                   help="heatmap: one heatmap per planning depth, e.g. 1 2")
    p.add_argument("--max-steps", type=int_at_least(1), default=None, help="stop the episode after this many steps")
    return p


def _body(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    if args.fps is not None and not args.fps > 0:
        raise CLIError(f"--fps must be > 0, got {args.fps}")
    out = writable_file(args.out)
    kind = args.kind or ("video" if out.suffix.lower() in VIDEO_SUFFIXES else "trajectory")
    if args.checkpoint is not None:
        existing_file(args.checkpoint, "--checkpoint")
    try:
        policy, env = load_for_render(args.method, args.checkpoint, args.untrained, args.train_seed, args.env)
    except ImportError as exc:
        raise CLIError(str(exc)) from None
    try:
        if kind == "heatmap":
            written = render_heatmap(policy, env, args.seed, out, step=args.step, depths=args.depths,
                                     values=args.values)
        else:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                written = render_episode(policy, env, args.seed, out, kind, size=args.size,
                                         overlays=not args.no_overlays, values=args.values, every=args.every,
                                         max_steps=args.max_steps, fps=args.fps, gif_fallback=True,
                                         relation_key=args.relation)
            for w in caught:
                print(f"crowdnav-render: warning: {w.message}", file=sys.stderr)
    except ImportError as exc:  # a missing optional dependency names its extra
        raise CLIError(str(exc)) from None
    print(written)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run("crowdnav-render", _body, argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
