"""Continuous actions, NumPy-integer actions, obstacle worlds and the PettingZoo env replay the
digests recorded before the step and reset path was rewritten for speed, bit for bit."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

DATA = Path(__file__).resolve().parents[1] / "data"


def _golden_module():
    spec = importlib.util.spec_from_file_location("make_env_speed_golden", DATA / "make_env_speed_golden.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


golden = _golden_module()
STORED = json.loads((DATA / "env_speed_digests.json").read_text())


@pytest.mark.parametrize("name", sorted(STORED))
def test_episodes_reproduce_the_digests_of_the_code_before_the_speed_rewrite(name):
    now = golden.digests([name])[name]
    changed = [s for s, d in STORED[name].items() if now[s] != d]
    assert not changed, f"{name}: episodes changed for seeds {changed}"


def test_every_case_of_the_generator_is_pinned():
    assert set(STORED) == set(golden.CASES) | set(golden.PARALLEL_CASES)
