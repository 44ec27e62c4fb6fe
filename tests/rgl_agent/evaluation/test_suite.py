"""crowdnav-bench --suite: every method over every world of the suite, as method x world tables."""

from __future__ import annotations

import json

import pytest

from rgl_agent.evaluation.cli import main as bench
from rgl_agent.evaluation.suite import GENERALISATION

TINY = ["--suite", "generalisation", "--methods", "orca", "--orca-margins", "0", "--episodes", "2", "--workers", "1",
        "--no-progress"]


def test_a_tiny_suite_writes_every_output_with_one_cell_per_method_and_world(tmp_path):
    assert bench([*TINY, "--out", str(tmp_path)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["episodes.json", "suite.json", "suite.md", "suite.png"]
    doc = json.loads((tmp_path / "suite.json").read_text())
    assert [w["name"] for w in doc["worlds"]] == [w.name for w in GENERALISATION]
    assert set(doc["rows"]) == {"orca"} and len(doc["rows"]["orca"]) == len(GENERALISATION)
    records = json.loads((tmp_path / "episodes.json").read_text())
    assert len(records) == 2 * len(GENERALISATION) and {r["world"] for r in records} == set(doc["rows"]["orca"])
    success = next(line for line in (tmp_path / "suite.md").read_text().splitlines() if line.startswith("| ORCA |"))
    assert success.count("(paper 0.43)") == 1  # the paper's number in its own world only


@pytest.mark.parametrize("extra", [["--env", "CrowdSquare-v0"], ["--human-num", "7"], ["--robot-visible"],
                                   ["--set", "time_limit=40"], ["--cases", "legacy"]])
def test_the_suite_refuses_settings_that_each_world_sets_itself(extra, tmp_path, capsys):
    assert bench([*TINY, *extra, "--out", str(tmp_path)]) == 2
    assert extra[0] in capsys.readouterr().err
