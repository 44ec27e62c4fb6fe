"""The trainer's output is bit-identical to golden values recorded from it before it was split into
phase modules: every update's losses, the final weights' sha256, the checkpoint counters and the
CSV logs (without wall-clock columns) of tiny seeded runs of three methods, uninterrupted and
resumed from the run folder. ``tests/data/make_training_golden.py`` makes (and rechecks) them."""

from __future__ import annotations

import importlib.util
import json
import shutil
from pathlib import Path

import pytest
from conftest import DATA

_SCRIPT = DATA / "make_training_golden.py"
_spec = importlib.util.spec_from_file_location("make_training_golden", _SCRIPT)
golden = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(golden)

WANT = json.loads(golden.GOLDEN.read_text())


def _run(method: str, out: Path, resume: str | None = None) -> dict:
    return json.loads(json.dumps(golden.run(method, out, resume)))  # as the golden file holds it


def _recorded_part(got, want):
    """``got`` restricted to the keys ``want`` has, recursively: settings added to the configs since
    the golden run was recorded (with defaults that keep the old behaviour) are not compared."""
    if isinstance(got, dict) and isinstance(want, dict):
        return {k: _recorded_part(got[k], want[k]) if k in got else got.get(k) for k in want}
    return got


def _assert_equal(got: dict, want: dict) -> None:
    for key, value in want.items():  # one key at a time, so that a failure names what changed
        have = _recorded_part(got[key], value) if key == "config" else got[key]
        assert have == value, f"{key} differs from the golden run"


def test_golden_schedule_is_the_recorded_one():
    assert WANT["schedule"] == json.loads(json.dumps(golden.SCHEDULE))


@pytest.mark.parametrize("method", golden.METHODS)
def test_uninterrupted_tiny_run_equals_the_golden_values(tmp_path, method):
    got = _run(method, tmp_path / "run")
    # IL: 3 epochs over the 85 kept demonstration steps (5 minibatches of 16 and one of 5); RL: 16 episodes x 3
    assert len(got["losses"]) == 3 * 6 + 16 * 3
    _assert_equal(got, WANT["methods"][method])


def test_run_stopped_mid_rl_and_resumed_equals_the_golden_values(tmp_path):
    """mp-rgl-multistep (fused update, async collection with a round in flight at the stop):
    ``learn(stop_after_s=0)`` stops after the first RL round with a checkpoint; the resumed run
    equals the uninterrupted one, except that the stop added one validation (logged at that RL
    episode; validation does not touch the weights, the RNG streams or later episodes)."""
    method = "mp-rgl-multistep"
    got = _run(method, tmp_path / "run", "stop")
    stop_at = str(golden.SCHEDULE["num_envs"])
    assert [r["rl_episode"] for r in got["val"]].count(stop_at) == 1
    got["val"] = [r for r in got["val"] if r["rl_episode"] != stop_at]
    _assert_equal(got, WANT["methods"][method])


def test_checkpoint_written_by_the_unsplit_trainer_resumes_to_the_golden_values(tmp_path):
    """``tests/data/run_stopped_mid_rl`` is the run folder the Trainer of 5855aec left after
    ``learn(stop_after_s=0)`` on rgl-linear's golden schedule (stage "rl" after the first round,
    with the weights of the round in flight): the current code resumes it to the end of the
    uninterrupted run (its one extra validation at the stop aside)."""
    out = tmp_path / "run"
    shutil.copytree(DATA / "run_stopped_mid_rl", out)
    got = json.loads(json.dumps(golden.resume(out)))
    want = WANT["methods"]["rgl-linear"]
    done_before = 3 * 6 + golden.SCHEDULE["num_envs"] * golden.SCHEDULE["train_batches"]  # IL, then one RL round
    assert got["losses"] == want["losses"][done_before:]
    got["losses"] = want["losses"]
    stop_at = str(golden.SCHEDULE["num_envs"])
    got["val"] = [r for r in got["val"] if r["rl_episode"] != stop_at]
    _assert_equal(got, want)
