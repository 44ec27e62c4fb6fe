"""rgl_agent.training.report's copy-logs: a run's logs copied whole, a run folder lacking one refused."""

from __future__ import annotations

import pytest

from rgl_agent.training.report import RUN_LOGS, copy_logs, main


def _fake_run(folder):
    folder.mkdir()
    for k, name in enumerate(RUN_LOGS):
        (folder / name).write_text(f"{name} contents {k}\n")
    return folder


def test_copy_logs_writes_every_run_log_byte_for_byte_into_a_new_folder(tmp_path):
    run = _fake_run(tmp_path / "run")
    written = copy_logs(run, tmp_path / "logs" / "name")
    assert [p.name for p in written] == list(RUN_LOGS)
    assert all(p.read_bytes() == (run / p.name).read_bytes() for p in written)
    assert sorted(p.name for p in (tmp_path / "logs" / "name").iterdir()) == sorted(RUN_LOGS)  # no temporaries


def test_copy_logs_refuses_a_run_folder_lacking_a_log_naming_it(tmp_path):
    run = _fake_run(tmp_path / "run")
    (run / "val.csv").unlink()
    with pytest.raises(FileNotFoundError, match=r"lacks \['val.csv'\]"):
        main(["copy-logs", str(run), "--dest", str(tmp_path / "logs")])
    assert not (tmp_path / "logs").exists()
