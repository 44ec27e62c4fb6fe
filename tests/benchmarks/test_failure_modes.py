"""benchmarks/experiments/generalist/failure_modes.py: hand-made trajectories get the class their
shape says, the episodes are the suite's (the same events as its evaluation), and a tiny run writes
its Markdown and JSON."""

from __future__ import annotations

import importlib.util
import json
import math
import sys

import numpy as np
import pytest
from conftest import REPO

from crowdnav_env import benchmark_seeds
from rgl_agent.evaluation import PolicySpec, evaluate_jobs
from rgl_agent.evaluation.suite import GENERALISATION, suite_jobs

SCRIPT = REPO / "benchmarks" / "experiments" / "generalist" / "failure_modes.py"
DT = 0.25  # s, the benchmark's time step
START, GOAL = np.array([0.0, -4.0]), np.array([0.0, 4.0])
STEPS = 120  # a 30 s timeout


def _script():
    spec = importlib.util.spec_from_file_location("failure_modes_script", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up while being built
    spec.loader.exec_module(module)
    return module


fm = _script()


def _infos(steps: int, min_dist: float = 1.0, **last: float) -> list[dict]:
    infos = [{"event": "none", "min_dist": min_dist} for _ in range(steps)]
    infos[-1].update(last)
    return infos


def _timeout_class(positions: np.ndarray) -> tuple[str, object]:
    path = float(np.hypot(*np.diff(positions, axis=0).T).sum())
    infos = _infos(len(positions) - 1, event="timeout")
    m = fm.measure(positions, GOAL, path, infos, DT)
    return fm.classify("timeout", infos[-1], m), m


def _walk(waypoints, speed: float, steps: int = STEPS) -> np.ndarray:
    """(steps + 1, 2) positions moving at ``speed`` m/s along the waypoints, then staying at the last."""
    points = [np.asarray(waypoints[0], float)]
    for a, b in zip(waypoints[:-1], waypoints[1:]):
        a, b = np.asarray(a, float), np.asarray(b, float)
        n = max(1, round(np.hypot(*(b - a)) / (speed * DT)))
        points += [a + (b - a) * k / n for k in range(1, n + 1)]
    points = points[: steps + 1]
    points += [points[-1]] * (steps + 1 - len(points))
    return np.stack(points)


def test_a_robot_that_never_moves_is_frozen():
    cls, m = _timeout_class(np.repeat(START[None], STEPS + 1, axis=0))
    assert cls == fm.FROZEN
    assert m.stopped_fraction == 1.0 and m.max_offset == 0.0 and m.path_ratio == 0.0
    assert m.final_goal_distance == pytest.approx(8.0)


def test_a_robot_that_goes_six_metres_sideways_and_keeps_moving_is_a_detour():
    back_and_forth = [START, START + (6.0, 0.0)] * 6
    cls, m = _timeout_class(_walk(back_and_forth, speed=1.0))
    assert cls == fm.DETOUR
    assert m.max_offset == pytest.approx(6.0) and m.max_retreat == 0.0 and m.stopped_fraction == 0.0


def test_a_robot_that_backs_away_six_metres_behind_its_start_is_a_retreat_not_a_detour():
    # the robot-centric generalist's circle-15 timeouts: from y = -4 back to y = -10, then round
    cls, m = _timeout_class(_walk([START, (0.0, -10.0), (3.0, -9.0), (3.0, -2.0)], speed=1.0))
    assert cls == fm.RETREAT
    assert m.max_retreat == pytest.approx(6.0) and m.max_offset == pytest.approx(6.0)


def test_a_robot_pacing_along_the_line_is_a_detour_by_its_path_ratio():
    pacing = [START, (0.0, 0.0)] * 10
    cls, m = _timeout_class(_walk(pacing, speed=1.0))
    assert cls == fm.DETOUR
    assert m.max_offset == 0.0 and m.path_ratio > fm.DETOUR_PATH_RATIO


def test_a_robot_stopped_within_a_metre_of_the_goal_is_blocked_near_goal_not_frozen():
    cls, m = _timeout_class(_walk([START, (0.0, 3.3)], speed=1.0))
    assert cls == fm.BLOCKED_NEAR_GOAL
    assert m.final_goal_distance == pytest.approx(0.7) and m.stopped_fraction > fm.FROZEN_FRACTION


def test_a_slow_steady_robot_short_of_the_goal_is_an_other_timeout():
    cls, m = _timeout_class(_walk([START, GOAL], speed=0.15))
    assert cls == fm.OTHER_TIMEOUT
    assert m.stopped_fraction == 0.0 and m.final_goal_distance == pytest.approx(3.5, abs=0.01)


def test_a_robot_stopped_for_exactly_half_the_steps_is_not_frozen():
    # five 3 m legs along the line at 1 m/s (60 steps, path ratio 15 / 8), then 60 steps stopped 5 m short
    positions = _walk([START, (0.0, -1.0)] * 3, speed=1.0)
    cls, m = _timeout_class(positions)
    assert m.stopped_fraction == 0.5 and m.path_ratio == pytest.approx(15 / 8) and cls == fm.OTHER_TIMEOUT


def test_collisions_split_by_the_last_steps_obstacle_clearance():
    m = fm.measure(_walk([START, (0.0, -3.0)], 1.0, steps=4), GOAL, 1.0, _infos(4), DT)
    wall = _infos(4, min_dist_obstacles=-0.01, min_dist_agents=0.8)[-1]
    human = _infos(4, min_dist_obstacles=0.4, min_dist_agents=-0.02)[-1]
    assert fm.classify("collision", wall, m) == fm.COLLISION_OBSTACLE
    assert fm.classify("collision", human, m) == fm.COLLISION_HUMAN
    assert fm.classify("collision", _infos(4, min_dist=-0.05)[-1], m) == fm.COLLISION_HUMAN  # no obstacles
    assert fm.classify("success", human, m) == "success"


def test_min_human_distance_reads_the_agents_distance_and_is_none_without_humans():
    positions = _walk([START, (0.0, -3.0)], 1.0, steps=4)
    infos = _infos(4, min_dist=0.9)
    for info, agents in zip(infos, (0.7, 0.4, 0.6, 0.5)):
        info.update(min_dist=0.1, min_dist_agents=agents)  # min_dist covers a wall 0.1 m away
    assert fm.measure(positions, GOAL, 1.0, infos, DT).min_human_distance == pytest.approx(0.4)
    alone = fm.measure(positions, GOAL, 1.0, _infos(4, min_dist=math.inf), DT)
    assert alone.min_human_distance is None


def test_bad_trajectories_and_events_name_the_bad_value():
    positions = _walk([START, (0.0, -3.0)], 1.0, steps=4)
    with pytest.raises(ValueError, match="3 infos for 4 steps"):
        fm.measure(positions, GOAL, 1.0, _infos(3), DT)
    with pytest.raises(ValueError, match="start and goal coincide"):
        fm.measure(positions, START, 1.0, _infos(4), DT)
    m = fm.measure(positions, GOAL, 1.0, _infos(4), DT)
    with pytest.raises(ValueError, match="got 'none'"):
        fm.classify("none", {}, m)


def test_the_episodes_end_with_the_events_and_records_the_suites_evaluation_gives():
    world = next(w for w in GENERALISATION if w.name == "circle, 10 humans")
    spec = PolicySpec("mp-rgl-rc", train_seed=0)
    seeds = benchmark_seeds("test")[:3]
    result = fm.analyse(spec, [world], seeds, plots=0, out=None, progress=False)
    (evaluation,) = evaluate_jobs(suite_jobs([spec], [world], seeds), workers=1)
    rows = result["episodes"][world.name]
    assert [r["seed"] for r in rows] == seeds
    assert [r["event"] for r in rows] == [r["event"] for r in evaluation.records]
    assert [r["nav_time"] for r in rows] == [r["nav_time"] for r in evaluation.records]
    assert [r["steps"] for r in rows] == [r["steps"] for r in evaluation.records]


def test_a_tiny_orca_run_writes_markdown_and_json_with_every_world_and_episode(tmp_path, capsys):
    worlds = ["circle, 20 humans", "doorway"]
    assert fm.main(["--methods", "orca", "--worlds", *worlds, "--episodes", "2", "--plots", "1",
                    "--out", str(tmp_path), "--no-progress"]) == 0
    folder = tmp_path / "orca"
    doc = json.loads((folder / "failure_modes.json").read_text())
    assert list(doc["worlds"]) == worlds and doc["meta"]["episodes"] == 2
    assert doc["meta"]["machine"] and "--episodes 2" in doc["meta"]["command"]
    for name in worlds:
        rows = doc["episodes"][name]
        assert [r["seed"] for r in rows] == benchmark_seeds("test")[:2]
        assert all(r["class"] in ("success", *fm.FAILURE_CLASSES) for r in rows)
        counts = doc["worlds"][name]["counts"]
        assert sum(counts.values()) == sum(r["class"] != "success" for r in rows)
    assert all((folder / p).is_file() for p in doc["plots"])
    text = (folder / "failure_modes.md").read_text()
    assert all(f"| {name} | 2 |" in text for name in worlds) and doc["meta"]["command"] in text


def test_an_unknown_world_is_one_error_line_naming_the_valid_ones(tmp_path, capsys):
    assert fm.main(["--methods", "orca", "--worlds", "moon", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown world(s) ['moon']" in err[0] and "'corridor'" in err[0]
