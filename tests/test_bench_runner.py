"""The benchmark runner: hand-checkable metrics on scripted episodes, worker parity, bad input."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from benchmarks import run as bench
from benchmarks.runner import MethodSpec, evaluate, evaluate_many
from crowdnav_env import CrowdNavConfig
from crowdnav_env.metrics import return_upper_bound, summarize

GAMMA = 0.9 ** 0.25


class StraightLine:
    """Full speed towards +y: the discrete action 1 + 4 * 5 + 4, for a single or batched observation."""

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        batch = np.asarray(observation["robot"]).ndim == 2
        n = len(observation["robot"]) if batch else 1
        actions = np.full(n, 1 + 4 * 5 + 4)
        return (actions if batch else actions[0]), state


def straight_line(env):
    return StraightLine()


def test_straight_line_on_an_empty_crowd_by_hand():
    seeds = [1000, 1001, 1002]
    records = evaluate(MethodSpec("script", factory=straight_line), {"human_num": 0}, seeds, workers=1)
    assert [r["seed"] for r in records] == seeds
    for r in records:
        assert r["event"] == "success" and r["steps"] == 31 and r["nav_time"] == pytest.approx(7.75)
        # one reward, +1, on step 31: the return from step s is gamma^(30 - s)
        assert r["avg_return"] == pytest.approx(sum(GAMMA**j for j in range(31)) / 31)
        assert r["discounted_return"] == pytest.approx(GAMMA**30)
        assert r["path_length"] == pytest.approx(7.75)
        assert r["discomfort_steps"] == 0
    s = summarize(records, CrowdNavConfig(human_num=0))
    assert (s["success"], s["collision"], s["timeout"]) == (1.0, 0.0, 0.0)
    assert s["nav_time"] == pytest.approx(7.75) and s["extra_time"] == pytest.approx(-0.25)
    assert s["max_diff"] == pytest.approx(return_upper_bound(CrowdNavConfig()) - s["avg_return"])
    assert return_upper_bound(CrowdNavConfig()) == pytest.approx(0.6846, abs=1e-4)
    assert math.isnan(s["discomfort_min_dist"]) and s["discomfort_per_s"] == 0.0


def test_summary_of_mixed_outcomes_by_hand():
    cfg = CrowdNavConfig()
    base = {"steps": 4, "discounted_return": 0.0, "avg_return": 0.0, "path_length": 1.0}
    recs = [
        {**base, "event": "success", "nav_time": 10.0, "discomfort_steps": 2, "discomfort_min_dist_sum": 0.2, "avg_return": 0.5},
        {**base, "event": "success", "nav_time": 12.0, "discomfort_steps": 0, "discomfort_min_dist_sum": 0.0, "avg_return": 0.3},
        {**base, "event": "collision", "nav_time": 3.0, "discomfort_steps": 1, "discomfort_min_dist_sum": 0.05, "avg_return": -0.2},
        {**base, "event": "timeout", "nav_time": 30.0, "discomfort_steps": 0, "discomfort_min_dist_sum": 0.0, "avg_return": 0.0},
    ]
    s = summarize(recs, cfg)
    assert (s["success"], s["collision"], s["timeout"]) == (0.5, 0.25, 0.25)
    assert s["extra_time"] == pytest.approx(11.0 - 8.0)
    assert s["avg_return"] == pytest.approx(0.15)
    assert s["discomfort_per_s"] == pytest.approx(3 / 55.0)
    assert s["discomfort_min_dist"] == pytest.approx(0.25 / 3)


def test_workers_give_the_same_records_as_one_process():
    spec = MethodSpec("orca", policy_kwargs={"safety_margin": 0.1}, env_overrides={"action_type": "continuous"})
    seeds = list(range(1000, 1060))  # more than two lockstep chunks
    one = evaluate(spec, {}, seeds, workers=1)
    two = evaluate(spec, {}, seeds, workers=2)
    strip = lambda rs: [{k: v for k, v in r.items() if k != "decision_ms_batched"} for r in rs]
    assert strip(one) == strip(two)
    assert {r["event"] for r in one} <= {"success", "collision", "timeout"}


def test_unknown_method_and_missing_checkpoint_errors(tmp_path):
    with pytest.raises(ValueError, match=r"unknown method 'sarl'; valid methods are \["):
        evaluate_many([MethodSpec("sarl")], {}, [1000], workers=1)
    missing = tmp_path / "nope.safetensors"
    with pytest.raises(FileNotFoundError, match="nope.safetensors"):
        evaluate_many([MethodSpec("mp-rgl-onestep", checkpoint=str(missing))], {}, [1000], workers=1)
    with pytest.raises(SystemExit, match=r"unknown method\(s\) \['sarl'\]"):
        bench.main(["--methods", "sarl", "--out", str(tmp_path)])
    with pytest.raises(SystemExit, match="nope.safetensors"):
        bench.main(["--methods", "mp-rgl-onestep", "--checkpoint", f"mp-rgl-onestep={missing}", "--out", str(tmp_path)])
    assert not (tmp_path / "table.md").exists()


def test_cli_writes_every_output(tmp_path):
    assert bench.main(["--methods", "orca", "--episodes", "6", "--workers", "1", "--no-progress", "--out", str(tmp_path)]) == 0
    table = (tmp_path / "table.md").read_text()
    assert "| ORCA | 1 |" in table and "0.43" in table  # the paper's number beside ours
    records = json.loads((tmp_path / "episodes.json").read_text())
    assert len(records) == 12  # margins 0 and 0.2, 6 episodes each
    assert (tmp_path / "episodes.csv").read_text().count("\n") == 13
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert set(summary["rows"]) == {"orca", "orca (margin 0.2)"}
    assert (tmp_path / "table.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(tmp_path.glob("*.tmp"))
