"""crowdnav-bench --suite: every method over every world of the suite, as method x world tables, every chunk
of the suite in one pool, and a killed suite resumed from its finished chunks."""

from __future__ import annotations

import json

import pytest

from crowdnav_env import benchmark_seeds
from rgl_agent.evaluation import PolicySpec, evaluate_specs
from rgl_agent.evaluation.chunk_store import ChunkStore
from rgl_agent.evaluation.cli import default_rows, default_specs, parse_checkpoints
from rgl_agent.evaluation.cli import main as bench
from rgl_agent.evaluation.resolve import row_name
from rgl_agent.evaluation.suite import GENERALISATION, World, run_suite, suite_result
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
    checkpoints = parse_checkpoints([f"rgl-linear:unicycle-generalist={path}"])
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


# --------------------------------------------------------------------------- one pool, resuming
ORCA = PolicySpec("orca", env_overrides={"action_type": "continuous"})
ORCA_MARGIN = PolicySpec("orca", label="orca (margin 0.2)", policy_kwargs={"safety_margin": 0.2},
                         env_overrides={"action_type": "continuous"})
SMALL_WORLDS = (World("square, 2 humans", "CrowdCircle-v0", {"human_num": 2, "scenario": "square_crossing"}),
                World("corridor", "CrowdCorridor-v0"))
SEEDS = benchmark_seeds("val")[:26]  # two chunks per (world, spec): 25 + 1


def strip_timing(records):
    return [{k: v for k, v in r.items() if k != "decision_ms_batched"} for r in records]


def as_json(rows):
    """Rows as suite.json writes them (a NaN metric, e.g. no discomfort, equals itself there)."""
    return json.dumps(rows, sort_keys=True)


class Stop(Exception):
    """Stands for a kill: raised by a progress hook after some chunks."""


def test_one_pool_over_the_suite_gives_the_rows_and_records_of_one_evaluation_per_world():
    pooled = run_suite([ORCA, ORCA_MARGIN], SMALL_WORLDS, SEEDS, workers=2)
    per_world = [e for w in SMALL_WORLDS for e in evaluate_specs([ORCA, ORCA_MARGIN], w.env_kwargs(), SEEDS, workers=1)]
    expected = suite_result(SMALL_WORLDS, per_world)
    assert as_json(pooled["rows"]) == as_json(expected["rows"])
    assert list(pooled["rows"]) == ["orca", "orca (margin 0.2)"]
    assert strip_timing(pooled["records"]) == strip_timing(expected["records"])
    assert [r["world"] for r in pooled["records"][:: len(SEEDS)]] == [w.name for w in SMALL_WORLDS for _ in range(2)]


def test_a_suite_stopped_after_three_chunks_resumes_to_the_uninterrupted_result_running_only_the_fourth(tmp_path):
    whole = run_suite([ORCA], SMALL_WORLDS, SEEDS, workers=1)
    finished: list[int] = []

    def stop_after_three_chunks(n):
        finished.append(n)
        if len(finished) == 3:
            raise Stop

    with pytest.raises(Stop):
        run_suite([ORCA], SMALL_WORLDS, SEEDS, workers=1, progress=stop_after_three_chunks,
                  store=ChunkStore(tmp_path, resume=False))
    assert len(ChunkStore(tmp_path).files()) == 3
    ran: list[int] = []
    resumed = run_suite([ORCA], SMALL_WORLDS, SEEDS, workers=1, progress=ran.append,
                        store=ChunkStore(tmp_path, resume=True))
    assert ran == [len(SEEDS) - 25]  # 2 worlds x 2 chunks (25 + 1 seeds), 3 stored: the last world's second
    assert as_json(resumed["rows"]) == as_json(whole["rows"])
    assert strip_timing(resumed["records"]) == strip_timing(whole["records"])
    assert len(ChunkStore(tmp_path).files()) == 4


def test_a_suite_killed_mid_way_and_rerun_with_resume_writes_the_rows_of_an_uninterrupted_run(tmp_path, capsys):
    """The command in a process of its own, SIGKILLed once its first chunk is on disk, then run
    again with --resume: it reuses what the killed run finished and writes the uninterrupted rows."""
    import signal
    import subprocess
    import sys
    import time

    assert bench([*TINY, "--out", str(tmp_path / "whole")]) == 0
    out = tmp_path / "killed"
    entry = "import sys; from rgl_agent.evaluation.cli import main; raise SystemExit(main())"
    proc = subprocess.Popen([sys.executable, "-c", entry, *TINY, "--out", str(out)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and proc.poll() is None and not list((out / "chunks").glob("*.json")):
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    stored = len(list((out / "chunks").glob("*.json")))
    assert 1 <= stored < len(GENERALISATION) and not (out / "suite.json").exists()
    capsys.readouterr()
    assert bench([*TINY, "--resume", "--out", str(out)]) == 0
    assert f"resuming: {stored} of {len(GENERALISATION)} chunks" in capsys.readouterr().err
    rows = json.loads((out / "suite.json").read_text())["rows"]
    assert as_json(rows) == as_json(json.loads((tmp_path / "whole" / "suite.json").read_text())["rows"])
