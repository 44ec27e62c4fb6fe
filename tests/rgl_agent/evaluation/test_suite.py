"""crowdnav-bench --suite: every method over every world of the suite, as method x world tables."""

from __future__ import annotations

import json

import pytest

from rgl_agent.evaluation.cli import _parse_checkpoints, default_rows, default_specs
from rgl_agent.evaluation.cli import main as bench
from rgl_agent.evaluation.resolve import row_name
from rgl_agent.evaluation.suite import GENERALISATION
from rgl_agent.evaluation.table import row_label

TINY = ["--suite", "generalisation", "--methods", "orca", "--orca-margins", "0", "--episodes", "2", "--workers", "1",
        "--no-progress"]


def test_a_tiny_suite_writes_every_output_with_one_cell_per_method_and_world(tmp_path):
    assert bench([*TINY, "--out", str(tmp_path)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["chunks", "episodes.json", "suite.json", "suite.md",
                                                          "suite.png"]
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


# --------------------------------------------------------------------------- checkpoint variants
@pytest.fixture
def generalist_shipped(tmp_path, monkeypatch):
    """A pretrained folder shipping rgl-linear seed 0 as a specialist and as a generalist (the
    shipped specialist's file under both names: the rows only need the files to exist and load)."""
    import shutil

    import rgl_agent.pretrained as pretrained

    folder = tmp_path / "pretrained"
    folder.mkdir()
    for stem in ("rgl-linear-seed0", "rgl-linear-generalist-seed0"):
        shutil.copy(pretrained.pretrained_dir() / "rgl-linear-seed0.safetensors", folder / f"{stem}.safetensors")
    monkeypatch.setattr(pretrained, "pretrained_dir", lambda: folder)
    return folder


def test_the_suite_default_rows_add_every_shipped_variant_and_the_table_keeps_the_specialists(generalist_shipped):
    assert default_rows(None, None, suite=True) == [("orca", "specialist"), ("rgl-linear", "specialist"),
                                                    ("rgl-linear", "generalist")]
    assert default_rows(None, None, suite=False) == [("orca", "specialist"), ("rgl-linear", "specialist")]
    assert default_rows(["rgl-linear"], ["generalist"], suite=False) == [("rgl-linear", "generalist")]
    with pytest.raises(FileNotFoundError, match=r"shipped for 'mp-rgl-onestep' in variant\(s\) \['specialist', "
                                                r"'generalist', 'unicycle-generalist'\]"):
        default_rows(["mp-rgl-onestep"], None, suite=True)


def test_a_tiny_suite_of_a_variant_labels_its_row_and_gives_it_no_paper_number(generalist_shipped, tmp_path):
    out = tmp_path / "out"
    argv = ["--suite", "generalisation", "--methods", "rgl-linear", "--variants", "generalist", "--episodes", "1",
            "--workers", "1", "--no-progress", "--out", str(out)]
    assert bench(argv) == 0
    doc = json.loads((out / "suite.json").read_text())
    assert list(doc["rows"]) == ["rgl-linear (generalist)"]
    rows = [line for line in (out / "suite.md").read_text().splitlines() if line.startswith("| RGL-Linear")]
    assert len(rows) == 4 and all(r.startswith("| RGL-Linear (generalist) |") and "(paper" not in r for r in rows)


def test_a_checkpoint_named_with_a_variant_stands_in_for_that_rows_shipped_files(tmp_path, capsys):
    path = tmp_path / "best.safetensors"
    path.write_bytes(b"")
    checkpoints = _parse_checkpoints([f"rgl-linear:unicycle-generalist={path}"])
    assert checkpoints == {("rgl-linear", "unicycle-generalist"): [str(path)]}
    (spec,) = default_specs([("rgl-linear", "unicycle-generalist")], checkpoints, None, [0.0])
    assert (spec.checkpoint, spec.variant, spec.row) == (str(path), "unicycle-generalist",
                                                         "rgl-linear (unicycle-generalist)")
    assert dict(spec.env_overrides) == {"kinematics": "unicycle"}
    assert bench([*TINY, "--checkpoint", f"rgl-linear:unicycle={path}", "--out", str(tmp_path / "x")]) == 2
    assert "unknown variant 'unicycle'; valid are ['specialist', 'generalist', 'unicycle-generalist']" in (
        capsys.readouterr().err)


def test_a_variant_rows_label_is_its_methods_label_with_the_variant():
    assert row_label("rgl-linear") == "RGL-Linear"
    assert row_label(row_name("rgl-linear", "generalist")) == "RGL-Linear (generalist)"
    assert row_label(row_name("mp-rgl-rc", "unicycle-generalist")) == (
        "MP-RGL-Multistep, robot-centric (d=2, w=2) (unicycle-generalist)")
    assert row_name("rgl-linear", "specialist") == "rgl-linear" and row_label("my policy") == "my policy"
