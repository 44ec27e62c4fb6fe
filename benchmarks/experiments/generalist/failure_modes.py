"""Why episodes fail, per world: every non-success of a policy in the generalisation suite's worlds,
classified from its trajectory.

    python benchmarks/experiments/generalist/failure_modes.py --methods mp-rgl-rc --variants generalist \\
        --checkpoint mp-rgl-rc:generalist=runs/generalist/mp-rgl-rc-generalist-seed0/best.safetensors --episodes 20

(with this checkout's packages importable: the script puts its checkout first on ``sys.path``).
Policies are named as ``crowdnav-bench`` takes them (``--methods``, ``--variants``, ``--checkpoint
METHOD[:VARIANT]=PATH``, ``--train-seeds``, ``--orca-margins``); ``--worlds`` picks worlds of
``rgl_agent.evaluation.suite.GENERALISATION`` by name (default: all ten), each with the variant's robot
added exactly as the suite adds it; the episodes are the first ``--episodes`` (default 50) test seeds
of each world, run by :func:`rgl_agent.evaluation.evaluate.trajectories`: the suite's chunks, envs and
greedy actions, so a seed ends here with the event ``crowdnav-bench --suite generalisation --episodes
N`` records for it.

Every episode is measured from its trajectory (robot positions before each step and after the last,
the step infos):

- final distance to the goal (m, robot centre to goal at the end);
- max offset (m): the largest distance of the robot's centre from the start-goal segment;
- max retreat (m): how far the robot got behind its start, along the start-goal direction (0 if never);
- path ratio: the recorder's path length (``EpisodeRecord.path_length``) over the straight start-goal
  distance;
- stopped fraction: the share of steps the robot moved slower than ``STOPPED_SPEED``;
- min distance to humans (m): the smallest boundary distance to any human over the episode, as the env
  measures it for the discomfort term (``info["min_dist_agents"]``, or ``min_dist`` in worlds without
  obstacles); none in a world without humans.

and every non-success gets one class, the first that applies:

- ``collision (human)`` / ``collision (obstacle)``: the final event is a collision, with a static
  obstacle or wall when the env's obstacle clearance of that step is negative, else with a human;
- timeouts: ``blocked near goal`` (ends within ``NEAR_GOAL_M`` of the goal), ``frozen`` (stopped for more
  than ``FROZEN_FRACTION`` of the steps), ``retreat`` (max retreat above ``RETREAT_M``: the robot ran back
  from the crowd instead of around it), ``detour`` (max offset above ``DETOUR_OFFSET_M`` or path ratio
  above ``DETOUR_PATH_RATIO``), ``other timeout``.

Outputs, per policy spec, in ``--out/<spec name>/`` (default
``benchmarks/experiments/generalist/failure_modes/``; the name is the row, e.g. ``mp-rgl-rc-generalist``,
with ``-seed<k>`` for a training seed): ``failure_modes.md`` (per world: outcome counts by class and the
timeouts' mean measures; the timeouts' mean measures by class over all worlds; the thresholds),
``failure_modes.json`` (the same and every episode's class and measures) and, with matplotlib
installed, ``plots/<world>-seed<seed>.png``: the first ``--plots`` (default 3) failed episodes of each
world drawn by ``rgl_agent.viz.plot_trajectory``. Each file records the command, the machine and the
commit. One process, one torch thread.
"""

from __future__ import annotations

import json
import math
import re
import shlex
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Sequence

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[2]
if str(ROOT) not in sys.path:  # run from any checkout without installing it
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from crowdnav_env import CrowdNavConfig, benchmark_seeds  # noqa: E402
from crowdnav_env.atomic import atomic_write  # noqa: E402
from crowdnav_env.obstacle_geometry import point_segment_distance  # noqa: E402
from rgl_agent.cli_common import ArgumentParser, CLIError, int_at_least, run, writable_dir  # noqa: E402
from rgl_agent.evaluation.cli import add_policy_arguments, first_seeds, policy_specs  # noqa: E402
from rgl_agent.evaluation.evaluate import Trajectory, trajectories  # noqa: E402
from rgl_agent.evaluation.provenance import git_rev, machine_line  # noqa: E402
from rgl_agent.evaluation.resolve import PolicySpec  # noqa: E402
from rgl_agent.evaluation.suite import GENERALISATION, World, suite_jobs  # noqa: E402

DEFAULT_OUT = HERE / "failure_modes"
DEFAULT_EPISODES = 50
DEFAULT_PLOTS = 3

#: m/s. Below the slowest moving action of the discrete action set (the smallest of the five
#: exponentially spaced speeds, (e^0.2 - 1) / (e - 1) * v_pref = 0.129 m/s at v_pref = 1 m/s): a step
#: slower than this is the stop action (or a unicycle turning on the spot), not slow progress.
STOPPED_SPEED = 0.1
#: Share of steps. "Most steps stopped": a robot that waits for more than half of a 30 s episode is
#: frozen, whatever it did in the rest.
FROZEN_FRACTION = 0.5
#: m. Sidestepping one human on the line needs about the two radii plus the discomfort distance
#: (0.3 + 0.3 + 0.2 m), passing a group of two or three side by side about 2 m; more than 3 m off the
#: start-goal segment is leaving the crowd's region (e.g. backing out behind the start), not dodging.
DETOUR_OFFSET_M = 3.0
#: Path length over the straight start-goal distance. Twice the straight line is a path that could
#: have crossed the world twice: circling or back-and-forth, even when it stays near the segment.
DETOUR_PATH_RATIO = 2.0
#: m. As far behind the start as a detour is off the line: backing out of the crowd, not the step or two
#: back that yielding to a crossing human takes (under 1 m at 1 m/s).
RETREAT_M = 3.0
#: m. Within a second of the goal at v_pref = 1 m/s (the goal counts as reached within the robot's
#: 0.3 m radius): the robot got there and was kept from the last metre.
NEAR_GOAL_M = 1.0

COLLISION_HUMAN = "collision (human)"
COLLISION_OBSTACLE = "collision (obstacle)"
BLOCKED_NEAR_GOAL = "blocked near goal"
FROZEN = "frozen"
RETREAT = "retreat"
DETOUR = "detour"
OTHER_TIMEOUT = "other timeout"
#: Every class of a non-success, in the order the tables show them.
FAILURE_CLASSES = (COLLISION_HUMAN, COLLISION_OBSTACLE, BLOCKED_NEAR_GOAL, FROZEN, RETREAT, DETOUR, OTHER_TIMEOUT)
TIMEOUT_CLASSES = (BLOCKED_NEAR_GOAL, FROZEN, RETREAT, DETOUR, OTHER_TIMEOUT)
#: The measures averaged over a world's timeouts: (field, column label, digits).
TIMEOUT_MEASURES = (("final_goal_distance", "final dist. to goal (m)", 2), ("max_offset", "max offset (m)", 2),
                    ("max_retreat", "max retreat (m)", 2), ("path_ratio", "path / straight", 2),
                    ("stopped_fraction", "stopped fraction", 2), ("min_human_distance", "min dist. to humans (m)", 2))


@dataclass(frozen=True)
class Measures:
    """What one trajectory shows. final_goal_distance, max_offset, max_retreat, min_human_distance in
    m (the last None in a world without humans); path_ratio and stopped_fraction are ratios (see the module
    docstring)."""

    final_goal_distance: float
    max_offset: float
    max_retreat: float
    path_ratio: float
    stopped_fraction: float
    min_human_distance: float | None


def measure(positions: np.ndarray, goal: np.ndarray, path_length: float, infos: Sequence[dict[str, Any]],
            time_step: float) -> Measures:
    """The measures of one episode. positions: (T + 1, 2) robot positions in m, from the start (before
    the first step) to the end; goal: (2,) in m; path_length: the episode record's path length in m;
    infos: the T step infos; time_step: s per step."""
    positions = np.asarray(positions, dtype=np.float64)
    goal = np.asarray(goal, dtype=np.float64)
    if positions.ndim != 2 or positions.shape[1] != 2 or len(positions) < 2:
        raise ValueError(f"positions must be (T + 1, 2) with T >= 1 steps, got shape {positions.shape}")
    if len(infos) != len(positions) - 1:
        raise ValueError(f"{len(infos)} infos for {len(positions) - 1} steps: one info per step is needed")
    if time_step <= 0.0:
        raise ValueError(f"time_step must be > 0 s, got {time_step}")
    start = positions[0]
    straight = float(np.hypot(*(goal - start)))
    if straight <= 0.0:
        raise ValueError(f"start and goal coincide at {start.tolist()}: no straight line to compare with")
    segment = np.concatenate([start, goal])[None, :]
    progress = (positions - start) @ ((goal - start) / straight)  # m along the start-goal direction
    speeds = np.hypot(*np.diff(positions, axis=0).T) / time_step
    # the discomfort term's distance: agents only (in worlds with obstacles min_dist also covers walls)
    human = min(float(info.get("min_dist_agents", info["min_dist"])) for info in infos)
    return Measures(final_goal_distance=float(np.hypot(*(positions[-1] - goal))),
                    max_offset=float(point_segment_distance(positions, segment).max()),
                    max_retreat=float(max(0.0, -progress.min())),
                    path_ratio=float(path_length) / straight,
                    stopped_fraction=float(np.mean(speeds < STOPPED_SPEED)),
                    min_human_distance=human if math.isfinite(human) else None)


def classify(event: str, final_info: dict[str, Any], measures: Measures) -> str:
    """"success", or the class of a non-success (:data:`FAILURE_CLASSES`; the rules in the module
    docstring) from the final event, the last step's info and the episode's measures."""
    if event == "success":
        return "success"
    if event == "collision":
        # the env's swept clearance to the obstacle edges in that step; a contact there is what ended it
        return COLLISION_OBSTACLE if final_info.get("min_dist_obstacles", math.inf) < 0.0 else COLLISION_HUMAN
    if event != "timeout":
        raise ValueError(f"event must be success, collision or timeout, got {event!r} (an episode cut short?)")
    if measures.final_goal_distance <= NEAR_GOAL_M:
        return BLOCKED_NEAR_GOAL
    if measures.stopped_fraction > FROZEN_FRACTION:
        return FROZEN
    if measures.max_retreat > RETREAT_M:
        return RETREAT
    if measures.max_offset > DETOUR_OFFSET_M or measures.path_ratio > DETOUR_PATH_RATIO:
        return DETOUR
    return OTHER_TIMEOUT


def episode_row(trajectory: Trajectory, time_step: float) -> dict[str, Any]:
    """One episode's seed, event, class, nav time (s), steps and measures."""
    ep = trajectory.episode
    positions = np.stack([o["robot"][:2] for o in ep.obs])
    goal = ep.obs[0]["robot"][5:7]
    measures = measure(positions, goal, ep.record.path_length, trajectory.infos, time_step)
    return {"seed": ep.seed, "event": ep.record.event,
            "class": classify(ep.record.event, trajectory.infos[-1], measures), "nav_time": ep.record.nav_time,
            "steps": ep.record.steps, **asdict(measures)}


def _mean(values: Sequence[float | None]) -> float | None:
    kept = [v for v in values if v is not None]
    return float(np.mean(kept)) if kept else None


def world_summary(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """A world's episodes: their count, the success rate, the count of each failure class, and the
    mean of every measure over the timeouts (None without timeouts)."""
    timeouts = [r for r in rows if r["class"] in TIMEOUT_CLASSES]
    return {"episodes": len(rows), "success": sum(r["class"] == "success" for r in rows) / len(rows),
            "counts": {c: sum(r["class"] == c for r in rows) for c in FAILURE_CLASSES},
            "timeouts": len(timeouts),
            "timeout_means": {field: _mean([r[field] for r in timeouts]) for field, _, _ in TIMEOUT_MEASURES}}


def spec_name(spec: PolicySpec) -> str:
    """A file name for a spec: its row in lower case, runs of other characters as "-", and
    ``-seed<k>`` for a training seed (``mp-rgl-rc (generalist)``, seed 0 -> ``mp-rgl-rc-generalist-seed0``)."""
    name = re.sub(r"[^a-z0-9.]+", "-", spec.row.lower()).strip("-")
    return name + (f"-seed{spec.train_seed}" if spec.train_seed is not None else "")


def world_slug(world: World) -> str:
    return re.sub(r"[^a-z0-9]+", "-", world.name.lower()).strip("-")


def _cell(value: float | None, digits: int) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def markdown(name: str, result: dict[str, Any], meta: dict[str, Any]) -> str:
    """The per-world tables of one spec."""
    worlds = result["worlds"]
    lines = [f"# Failure modes: {name}, {meta['episodes']} test episodes per world", "",
             f"Command: `{meta['command']}`  ",
             f"Machine: {meta['machine']}; {meta['wall_s']:.0f} s wall, one process; commit {meta['git']}; "
             f"{meta['date']}.", "",
             "## Outcomes by class (episodes)", "",
             "| world | episodes | success | " + " | ".join(FAILURE_CLASSES) + " |",
             "|---|---|---|" + "---|" * len(FAILURE_CLASSES)]
    for world, s in worlds.items():
        lines.append(f"| {world} | {s['episodes']} | {s['success']:.2f} | "
                     + " | ".join(str(s["counts"][c]) for c in FAILURE_CLASSES) + " |")
    lines += ["", "## Timeouts: mean measures", "",
              "| world | timeouts | " + " | ".join(label for _, label, _ in TIMEOUT_MEASURES) + " |",
              "|---|---|" + "---|" * len(TIMEOUT_MEASURES)]
    for world, s in worlds.items():
        lines.append(f"| {world} | {s['timeouts']} | "
                     + " | ".join(_cell(s["timeout_means"][f], d) for f, _, d in TIMEOUT_MEASURES) + " |")
    every = [r for rows in result["episodes"].values() for r in rows]
    lines += ["", "## Timeouts by class, all worlds: mean measures", "",
              "| class | timeouts | " + " | ".join(label for _, label, _ in TIMEOUT_MEASURES) + " |",
              "|---|---|" + "---|" * len(TIMEOUT_MEASURES)]
    for c in TIMEOUT_CLASSES:
        rows = [r for r in every if r["class"] == c]
        lines.append(f"| {c} | {len(rows)} | "
                     + " | ".join(_cell(_mean([r[f] for r in rows]), d) for f, _, d in TIMEOUT_MEASURES) + " |")
    t = meta["thresholds"]
    lines += ["", "## Classes", "",
              "The first that applies: a collision is with an obstacle or wall when the env's obstacle clearance of "
              "the last step is negative, else with a human; a timeout is *blocked near goal* when it ends within "
              f"{t['NEAR_GOAL_M']:g} m of the goal, *frozen* when more than {t['FROZEN_FRACTION']:g} of its steps "
              f"were slower than {t['STOPPED_SPEED']:g} m/s, *retreat* when the robot got more than "
              f"{t['RETREAT_M']:g} m behind its start (along the start-goal direction), *detour* when it got more "
              f"than {t['DETOUR_OFFSET_M']:g} m from the start-goal segment or its path is longer than "
              f"{t['DETOUR_PATH_RATIO']:g} x the straight line, else *other timeout*. Max offset: the largest "
              "distance from the start-goal segment; max retreat: the furthest behind the start; min dist. to "
              "humans: boundary distance, as the env measures it for the discomfort term (- in a world without "
              "humans). Every episode's class and measures are in failure_modes.json.", ""]
    return "\n".join(lines)


def plot_failures(folder: Path, world: World, config: CrowdNavConfig,
                  failed: list[tuple[Trajectory, dict[str, Any]]], count: int) -> list[str]:
    """The first ``count`` failed episodes of a world (its episodes' ``config``), one PNG each
    (``plot_trajectory``, the view widened to hold the robot's whole path, obstacle edges in grey).
    Returns the file names."""
    from rgl_agent.viz.episode import Episode, plot_trajectory

    names = []
    folder.mkdir(parents=True, exist_ok=True)
    for trajectory, row in failed[:count]:
        episode = Episode.from_rollout(trajectory.episode, trajectory.infos)
        fig = plot_trajectory(episode, config, title=f"{world.name}, seed {row['seed']}: {row['class']} "
                                                     f"at t = {row['nav_time']:.2f} s (labels: time in s)")
        ax = fig.axes[0]
        robot = episode.robot_positions
        lo = min(ax.get_xlim()[0], ax.get_ylim()[0], float(robot.min()) - 1.0)
        hi = max(ax.get_xlim()[1], ax.get_ylim()[1], float(robot.max()) + 1.0)
        ax.set_xlim(lo, hi)
        ax.set_ylim(lo, hi)
        for x1, y1, x2, y2 in episode.scenes[0].obstacles:
            ax.plot([x1, x2], [y1, y2], color="dimgray", lw=2.0, zorder=1)
        name = f"{world_slug(world)}-seed{row['seed']}.png"
        fig.savefig(folder / name)
        names.append(name)
    return names


def analyse(spec: PolicySpec, worlds: Sequence[World], seeds: Sequence[int], plots: int, out: Path | None,
            progress: bool = True) -> dict[str, Any]:
    """Every world's episodes of ``spec``: ``{"worlds": {name: summary}, "episodes": {name: rows},
    "plots": [file names]}``; with ``plots`` > 0, an ``out`` folder and matplotlib, the PNGs go to
    ``out/plots``."""
    can_plot = plots > 0 and out is not None
    if can_plot:
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            print("failure_modes: matplotlib is missing, no plots (pip install 'crowdnav-rgl[render]')",
                  file=sys.stderr)
            can_plot = False
    result: dict[str, Any] = {"worlds": {}, "episodes": {}, "plots": []}
    for world, job in zip(worlds, suite_jobs([spec], worlds, seeds)):
        t0 = time.perf_counter()
        config = CrowdNavConfig.from_kwargs(**{**job.env_kwargs, **spec.env_overrides})
        runs = trajectories(spec, job.env_kwargs, job.seeds)
        rows = [episode_row(t, config.time_step) for t in runs]
        result["worlds"][world.name] = world_summary(rows)
        result["episodes"][world.name] = rows
        failed = [(t, r) for t, r in zip(runs, rows) if r["class"] != "success"]
        if can_plot and failed:
            result["plots"] += [f"plots/{n}" for n in plot_failures(out / "plots", world, config, failed, plots)]
        if progress:
            s = result["worlds"][world.name]
            failures = "".join(f", {c} {n}" for c, n in s["counts"].items() if n)
            print(f"failure_modes: {spec_name(spec)} / {world.name}: success {s['success']:.2f}{failures} "
                  f"({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
    return result


def build_parser() -> ArgumentParser:
    ap = ArgumentParser(prog="failure_modes.py", description=__doc__.split("\n\n")[0])
    add_policy_arguments(ap, variants_default="every variant shipped", orca_margins=(0.0,))
    ap.add_argument("--worlds", nargs="+", default=None, metavar="WORLD",
                    help=f"worlds of the generalisation suite by name, of {[w.name for w in GENERALISATION]} "
                         "(default: all)")
    ap.add_argument("--episodes", type=int_at_least(1), default=DEFAULT_EPISODES,
                    help=f"the first N test seeds of each world (default {DEFAULT_EPISODES})")
    ap.add_argument("--plots", type=int_at_least(0), default=DEFAULT_PLOTS,
                    help=f"failed episodes drawn per world (default {DEFAULT_PLOTS}; 0: none)")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"output folder (default {DEFAULT_OUT})")
    ap.add_argument("--no-progress", action="store_true", help="no line per world on stderr")
    return ap


def pick_worlds(names: Sequence[str] | None) -> list[World]:
    """The suite's worlds of ``names`` in the suite's order (None: all)."""
    if names is None:
        return list(GENERALISATION)
    valid = [w.name for w in GENERALISATION]
    unknown = [n for n in names if n not in valid]
    if unknown:
        raise CLIError(f"--worlds: unknown world(s) {unknown}; valid are {valid}")
    return [w for w in GENERALISATION if w.name in names]


def _body(argv: Sequence[str] | None) -> int:
    import torch

    args = build_parser().parse_args(argv)
    worlds = pick_worlds(args.worlds)
    seeds = first_seeds(benchmark_seeds("test"), args.episodes, "test")
    specs = policy_specs(args, suite=True)
    names = [spec_name(s) for s in specs]
    if len(set(names)) != len(names):
        raise CLIError(f"two policy specs share an output name in {names}: give each checkpoint its own run")
    out = writable_dir(args.out)
    torch.set_num_threads(1)  # as every evaluation chunk runs
    command = "python benchmarks/experiments/generalist/failure_modes.py " + shlex.join(
        sys.argv[1:] if argv is None else argv)
    thresholds = {"STOPPED_SPEED": STOPPED_SPEED, "FROZEN_FRACTION": FROZEN_FRACTION, "RETREAT_M": RETREAT_M,
                  "DETOUR_OFFSET_M": DETOUR_OFFSET_M, "DETOUR_PATH_RATIO": DETOUR_PATH_RATIO,
                  "NEAR_GOAL_M": NEAR_GOAL_M}
    for spec, name in zip(specs, names):
        folder = out / name
        folder.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        result = analyse(spec, worlds, seeds, args.plots, folder, progress=not args.no_progress)
        meta = {"command": command, "spec": {"row": spec.row, "method": spec.method, "variant": spec.variant,
                                             "checkpoint": spec.checkpoint, "train_seed": spec.train_seed,
                                             "env_overrides": dict(spec.env_overrides)},
                "split": "test", "episodes": len(seeds), "thresholds": thresholds,
                "wall_s": time.perf_counter() - t0, "machine": machine_line(), "git": git_rev(Path(__file__)),
                "date": time.strftime("%Y-%m-%d")}
        atomic_write(folder / "failure_modes.json", json.dumps({"meta": meta, **result}, indent=1))
        text = markdown(name, result, meta)
        atomic_write(folder / "failure_modes.md", text)  # last: its presence means the spec completed
        print(text)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run("failure_modes.py", _body, argv)


if __name__ == "__main__":
    raise SystemExit(main())
