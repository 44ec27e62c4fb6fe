"""benchmarks/soak.py keeps working: a tiny soak writes a passing soak.md / soak.json."""

from __future__ import annotations

import importlib.util
import json

import torch
from conftest import REPO

SOAK = REPO / "benchmarks" / "soak.py"


def _load_soak():
    """The script as a module, loaded by path (``benchmarks/`` is not a package)."""
    spec = importlib.util.spec_from_file_location("soak_script", SOAK)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_tiny_soak_run(tmp_path, capsys):
    soak = _load_soak()
    threads = torch.get_num_threads()
    try:
        rc = soak.main(["--steps", "3000", "--decisions", "20", "--out", str(tmp_path)])
    finally:
        torch.set_num_threads(threads)  # soak sets 1; leave the other tests as they were
    result = json.loads((tmp_path / "soak.json").read_text())
    assert rc == 0 and result["passed"], result["checks"]
    assert result["random_action_steps"] >= 3000 and all(p["decisions"] >= 20 for p in result["policies"])
    assert result["memory_mb"]["end"] > 0 and len(result["settings"]) == len(soak.SETTINGS)
    md = (tmp_path / "soak.md").read_text()
    assert "**PASSED**" in md and "VmRSS" in md
    assert sorted(p.name for p in tmp_path.iterdir()) == ["soak.json", "soak.md"]  # no temporary file left
