"""benchmarks/bench_reset.py keeps working: a tiny run writes reset_speed.md / reset_speed.json."""

from __future__ import annotations

import importlib.util
import json

import pytest
from conftest import REPO

SCRIPT = REPO / "benchmarks" / "bench_reset.py"


def _load_script():
    """The script as a module, loaded by path (``benchmarks/`` is not a package)."""
    spec = importlib.util.spec_from_file_location("bench_reset_script", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_tiny_reset_benchmark_writes_one_row_per_human_count_with_its_command(tmp_path, capsys):
    script = _load_script()
    assert script.main(["--humans", "3", "6", "--resets", "4", "--repeats", "2", "--out", str(tmp_path)]) == 0
    result = json.loads((tmp_path / "reset_speed.json").read_text())
    assert [r["humans"] for r in result["rows"]] == [3, 6]
    assert all(r["reset_us"] > 0 for r in result["rows"])
    assert result["meta"]["command"].endswith("--out " + str(tmp_path))
    md = (tmp_path / "reset_speed.md").read_text()
    assert "| 3 |" in md and "| 6 |" in md and "Machine:" in md
    assert sorted(p.name for p in tmp_path.iterdir()) == ["reset_speed.json", "reset_speed.md"]


def test_reset_benchmark_refuses_zero_resets_naming_the_values():
    with pytest.raises(ValueError, match="got 0, 1"):
        _load_script().main(["--resets", "0", "--repeats", "1"])
