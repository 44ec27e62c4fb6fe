"""The original CrowdNav / RGL code's own test and validation cases, as :class:`Scenario` objects.

The published numbers were measured on cases that the originals draw from NumPy's legacy
generator seeded per case: test case i (0..499) from seed 1000 + i, validation case i (0..99)
from seed i. This module re-draws them from a local ``np.random.RandomState`` (the global NumPy
generator is never touched), in the originals' order:

- the robot first: start (0, -R), goal (0, R), heading pi / 2 (no draws);
- then each human in turn: with ``randomize_attributes``, v_pref = uniform(0.5, 1.5) and then
  radius = uniform(0.3, 0.5); then rejection tries of
  - circle crossing: three draws per try, angle = U * pi * 2, x noise = (U - 0.5) * v_pref,
    y noise = (U - 0.5) * v_pref; start p = R (cos angle, sin angle) + noise, goal -p; a try is
    rejected when p is closer than r_human + r_agent + discomfort_dist to any placed agent's start
    or goal (robot first, then earlier humans);
  - square crossing: a side sign first (U > 0.5 gives -1), then start tries
    (U * W/2 * sign, (U - 0.5) * W) rejected against placed starts, then goal tries
    (U * W/2 * -sign, (U - 0.5) * W) rejected against placed goals.

Run a case with ``env.reset(options={"scenario": case})``; :func:`legacy_resets` yields the reset
arguments of a whole split. See docs/worlds.md.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np

from .config import CrowdNavConfig
from .scenario import HumanSpec, RobotSpec, Scenario

__all__ = ["LEGACY_SPLITS", "legacy_case", "legacy_cases", "legacy_resets"]

#: split -> (first seed, number of cases) of the originals' case sets
LEGACY_SPLITS = {"test": (1000, 500), "val": (0, 100)}

_MAX_TRIES = 1_000_000  # per human; the benchmark's densities need a handful


def _split(split: str) -> tuple[int, int]:
    if split not in LEGACY_SPLITS:
        raise ValueError(f"split must be one of {sorted(LEGACY_SPLITS)}, got {split!r}")
    return LEGACY_SPLITS[split]


def legacy_case(index: int, split: str = "test", config: CrowdNavConfig | None = None) -> Scenario:
    """Case ``index`` of ``split`` for ``config`` (default: the benchmark's CrowdCircle-v0)."""
    first, count = _split(split)
    if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < count:
        raise ValueError(f"{split} case index must be an integer in [0, {count}), got {index!r}")
    config = CrowdNavConfig() if config is None else config
    if config.scenario not in ("circle_crossing", "square_crossing"):
        raise ValueError(
            f"legacy cases exist for circle_crossing and square_crossing, got scenario={config.scenario!r}"
        )
    if config.robot_num != 1:
        raise ValueError(f"legacy cases have one robot, got robot_num={config.robot_num}")
    rs = np.random.RandomState(first + index)
    r = config.circle_radius
    robot = RobotSpec((0.0, -r), (0.0, r), math.pi / 2)
    # placed agents as (start x, start y, goal x, goal y, radius)
    placed: list[tuple[float, float, float, float, float]] = [(0.0, -r, 0.0, r, config.robot_radius)]
    humans = []
    for j in range(config.human_num):
        if config.randomize_attributes:
            v_pref = float(rs.uniform(0.5, 1.5))
            radius = float(rs.uniform(0.3, 0.5))
        else:
            v_pref, radius = config.human_v_pref, config.human_radius
        if config.scenario == "circle_crossing":
            start, goal = _circle(rs, config, radius, v_pref, placed, j)
        else:
            start, goal = _square(rs, config, radius, placed, j)
        placed.append((start[0], start[1], goal[0], goal[1], radius))
        humans.append(HumanSpec(start, goal, radius, v_pref))
    return Scenario(robots=(robot,), humans=tuple(humans))


def _near(x: float, y: float, ax: float, ay: float, limit: float) -> bool:
    return bool(np.linalg.norm((x - ax, y - ay)) < limit)


def _circle(rs, config, radius, v_pref, placed, j):
    sep, r = config.discomfort_dist, config.circle_radius
    for _ in range(_MAX_TRIES):
        angle = rs.random_sample() * np.pi * 2
        px_noise = (rs.random_sample() - 0.5) * v_pref
        py_noise = (rs.random_sample() - 0.5) * v_pref
        px = r * np.cos(angle) + px_noise
        py = r * np.sin(angle) + py_noise
        if not any(_near(px, py, sx, sy, radius + ar + sep) or _near(px, py, gx, gy, radius + ar + sep)
                   for sx, sy, gx, gy, ar in placed):
            return (float(px), float(py)), (float(-px), float(-py))
    raise ValueError(f"legacy circle crossing could not place human {j} in {_MAX_TRIES} tries")


def _square(rs, config, radius, placed, j):
    sep, w = config.discomfort_dist, config.square_width
    sign = -1 if rs.random_sample() > 0.5 else 1
    for _ in range(_MAX_TRIES):
        px = rs.random_sample() * w * 0.5 * sign
        py = (rs.random_sample() - 0.5) * w
        if not any(_near(px, py, sx, sy, radius + ar + sep) for sx, sy, _, _, ar in placed):
            break
    else:
        raise ValueError(f"legacy square crossing could not place human {j}'s start in {_MAX_TRIES} tries")
    for _ in range(_MAX_TRIES):
        gx = rs.random_sample() * w * 0.5 * -sign
        gy = (rs.random_sample() - 0.5) * w
        if not any(_near(gx, gy, ax, ay, radius + ar + sep) for _, _, ax, ay, ar in placed):
            return (float(px), float(py)), (float(gx), float(gy))
    raise ValueError(f"legacy square crossing could not place human {j}'s goal in {_MAX_TRIES} tries")


def legacy_cases(split: str = "test", config: CrowdNavConfig | None = None) -> list[Scenario]:
    """Every case of ``split``: 500 for ``"test"``, 100 for ``"val"``, in case order."""
    _, count = _split(split)
    return [legacy_case(i, split, config) for i in range(count)]


def legacy_resets(split: str = "test", config: CrowdNavConfig | None = None) -> Iterator[dict]:
    """``reset`` keyword arguments, one per case: ``env.reset(**kw)`` runs that case
    (``{"seed": first + i, "options": {"scenario": case_i}}``; the seed only seeds the env's RNG
    for nonstop respawns, the case fixes every initial state)."""
    first, _ = _split(split)
    for i, case in enumerate(legacy_cases(split, config)):
        yield {"seed": first + i, "options": {"scenario": case}}
