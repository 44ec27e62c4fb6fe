"""crowdnav-bench: what it writes, where, that concurrent runs on one --out both succeed, and what a
rerun does with the chunks of an earlier one (with and without --resume)."""

from __future__ import annotations

import json
import subprocess
import sys

from rgl_agent.evaluation.cli import main as bench

ORCA_6 = ["--methods", "orca", "--episodes", "6", "--workers", "1", "--no-progress"]


def test_the_table_writes_every_output(tmp_path):
    assert bench([*ORCA_6, "--out", str(tmp_path)]) == 0
    table = (tmp_path / "table.md").read_text()
    assert "| ORCA | 1 |" in table and "0.43" in table  # the paper's number beside ours
    records = json.loads((tmp_path / "episodes.json").read_text())
    assert len(records) == 12  # margins 0 and 0.2, 6 episodes each
    assert (tmp_path / "episodes.csv").read_text().count("\n") == 13
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert set(summary["rows"]) == {"orca", "orca (margin 0.2)"}
    assert (tmp_path / "table.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["chunks", "episodes.csv", "episodes.json", "summary.json",
                                                          "table.md", "table.png"]
    assert len(list((tmp_path / "chunks").iterdir())) == 2  # one chunk of 6 seeds per margin, kept for --resume


def test_the_paper_column_appears_only_in_the_paper_setting(tmp_path):
    assert bench([*ORCA_6, "--human-num", "3", "--orca-margins", "0", "--out", str(tmp_path)]) == 0
    row = next(line for line in (tmp_path / "table.md").read_text().splitlines() if line.startswith("| ORCA |"))
    assert "0.43" not in row and row.count("| - |") >= 5


def test_the_default_output_is_a_folder_under_the_current_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert bench([*ORCA_6, "--orca-margins", "0"]) == 0
    assert (tmp_path / "crowdnav-results" / "table1" / "table.md").is_file()


def test_two_concurrent_runs_on_one_out_both_succeed_with_whole_files(tmp_path):
    out = tmp_path / "same"
    entry = "import sys; from rgl_agent.evaluation.cli import main; raise SystemExit(main())"
    argv = [sys.executable, "-c", entry, *ORCA_6, "--orca-margins", "0", "--out", str(out)]
    procs = [subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True) for _ in range(2)]
    errors = [p.communicate(timeout=300)[1] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], errors
    records = json.loads((out / "episodes.json").read_text())
    assert len(records) == 6 and json.loads((out / "summary.json").read_text())["rows"]["orca"]["train_seeds"] == 1
    assert not [p.name for p in out.iterdir() if p.name.startswith(".")], "temporary files left behind"


def test_a_rerun_without_resume_notes_the_earlier_chunks_and_runs_every_chunk_again(tmp_path, capsys):
    argv = [*ORCA_6, "--orca-margins", "0", "--out", str(tmp_path)]
    assert bench(argv) == 0
    assert "chunk file(s) of an earlier run" not in capsys.readouterr().err
    assert bench(argv) == 0
    assert (f"{tmp_path / 'chunks'} holds 1 chunk file(s) of an earlier run; running every chunk again (--resume "
            "reuses the matching ones)") in capsys.readouterr().err
    assert json.loads((tmp_path / "summary.json").read_text())["meta"]["chunks"] == {"total": 1, "reused": 0}


def test_a_rerun_with_resume_reuses_every_chunk_and_writes_the_same_rows(tmp_path, capsys):
    argv = [*ORCA_6, "--out", str(tmp_path)]
    assert bench(argv) == 0
    first = json.loads((tmp_path / "summary.json").read_text())
    capsys.readouterr()
    assert bench([*argv, "--resume"]) == 0
    assert "resuming: 2 of 2 chunks (12 of 12 episodes) reused" in capsys.readouterr().err
    again = json.loads((tmp_path / "summary.json").read_text())
    assert json.dumps(again["rows"], sort_keys=True) == json.dumps(first["rows"], sort_keys=True)
    assert again["meta"]["chunks"] == {"total": 2, "reused": 2}
