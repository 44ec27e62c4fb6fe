"""Training survives SIGKILL: a run killed with ``kill -9`` in the middle of RL resumes
from its last checkpoint with the same config, loses at most one checkpoint interval, and ends
exactly where an uninterrupted run with the same command ends (same episodes, same weights).

A tiny schedule (4 IL episodes, 64 RL episodes of 3 humans, checkpoints every 8 RL episodes)
through the real command line, ``python -m rgl_agent.training.cli``, in subprocesses.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

pytest.importorskip("rgl_agent.training.cli")

from rgl_agent.training.checkpoint import load_checkpoint  # noqa: E402

CHECKPOINT_INTERVAL = 8
RL_EPISODES = 64
NUM_ENVS = 2
ARGS = [
    "--method", "mp-rgl-onestep", "--seed", "3",
    "--il-episodes", "4", "--il-epochs", "2",
    "--rl-episodes", str(RL_EPISODES), "--checkpoint-interval", str(CHECKPOINT_INTERVAL), "--num-envs", str(NUM_ENVS),
    "--train-batches", "2", "--batch-size", "16", "--memory-capacity", "3000", "--target-update-interval", "16",
    "--epsilon-decay-episodes", "32", "--val-interval", "1000", "--val-episodes", "2",
    "--no-progress", "--env", json.dumps({"human_num": 3, "time_limit": 10.0}),
]
RUN_TIMEOUT_S = 240
# Fields of an episode row that do not depend on wall time.
STABLE = ("phase", "episode", "seed", "epsilon", "event", "steps", "return_t0", "avg_return", "kept", "value_loss",
          "motion_loss")


def _cmd(out: Path) -> list[str]:
    return [sys.executable, "-m", "rgl_agent.training.cli", "--out", str(out), *ARGS]


def _env() -> dict[str, str]:
    return {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "PYTHONHASHSEED": "0"}


def _run(out: Path) -> subprocess.CompletedProcess:
    r = subprocess.run(_cmd(out), env=_env(), capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    assert r.returncode == 0, f"crowdnav-train failed ({r.returncode}):\n{r.stdout}\n{r.stderr}"
    return r


def _rl_rows(out: Path) -> list[dict[str, str]]:
    with open(out / "episodes.csv", newline="") as f:
        return [r for r in csv.DictReader(f) if r.get("phase") == "rl"]


def _checkpoint_state(out: Path) -> dict | None:
    try:
        return load_checkpoint(out / "last.pt")["state"]
    except Exception:  # not there yet (the write is atomic, so never half-read)
        return None


def _kill_after_first_rl_checkpoint(out: Path) -> tuple[dict, int]:
    """Start a run, SIGKILL it once a checkpoint in the RL stage exists; returns the last
    checkpoint's state and the number of RL episode rows logged when it died."""
    proc = subprocess.Popen(_cmd(out), env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)
    try:
        t0 = time.monotonic()
        while True:
            st = _checkpoint_state(out)
            if st is not None and st["stage"] == "rl" and st["rl_episodes"] >= CHECKPOINT_INTERVAL:
                break
            if proc.poll() is not None:
                pytest.fail(f"the run ended (rc {proc.returncode}) before it could be killed: "
                            f"{proc.stderr.read().decode()[-2000:]}")
            assert time.monotonic() - t0 < RUN_TIMEOUT_S, "no RL checkpoint appeared"
            time.sleep(0.02)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()
        proc.stdout.close()
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    st = _checkpoint_state(out)
    assert st is not None
    return st, len(_rl_rows(out))


def _weights(path: Path) -> dict[str, torch.Tensor]:
    from safetensors.torch import load_file

    return load_file(str(path))


@pytest.fixture(scope="module")
def reference_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("reference") / "run"
    _run(out)
    return out


def test_sigkill_mid_rl_resumes_from_the_last_checkpoint(tmp_path, reference_run):
    out = tmp_path / "run"
    st, rows_at_kill = _kill_after_first_rl_checkpoint(out)
    config_before = (out / "config.json").read_text()
    killed_at = st["rl_episodes"]
    assert 0 < killed_at < RL_EPISODES, f"killed at {killed_at} RL episodes: not in the middle of the run"
    lost = rows_at_kill - killed_at
    assert 0 <= lost <= CHECKPOINT_INTERVAL, f"{lost} RL episodes past the checkpoint would be lost (> one interval)"
    rows_before = _rl_rows(out)[:killed_at]

    # other settings on the same folder are refused, and leave the checkpoint alone
    ck_bytes = (out / "last.pt").read_bytes()
    other = [a if a != "3" else "4" for a in _cmd(out)]  # --seed 3 -> --seed 4
    r = subprocess.run(other, env=_env(), capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    assert r.returncode == 2 and "other settings" in r.stderr and "seed" in r.stderr, (r.returncode, r.stderr[-2000:])
    assert (out / "last.pt").read_bytes() == ck_bytes and (out / "config.json").read_text() == config_before

    (out / ".last.pt.99999.tmp").write_bytes(b"half a checkpoint")  # what a kill mid-write leaves
    r = _run(out)  # the same command resumes
    summary = json.loads(r.stdout[r.stdout.index("{"):])
    assert summary["rl_episodes_done"] == RL_EPISODES
    assert not list(out.glob(".*.tmp")), "the resumed run kept the killed run's temporary files"
    assert (out / "config.json").read_text() == config_before, "the resumed run changed its config"

    rows = _rl_rows(out)
    assert [int(x["episode"]) for x in rows] == list(range(RL_EPISODES)), "RL episodes missing or repeated after resume"
    # the episodes before the checkpoint are kept as they were: it continued, it did not restart
    assert [{k: x[k] for k in STABLE} for x in rows[:killed_at]] == [{k: x[k] for k in STABLE} for x in rows_before]
    # and it ends where the uninterrupted run ends
    ref_rows = _rl_rows(reference_run)
    assert [{k: x[k] for k in STABLE} for x in rows] == [{k: x[k] for k in STABLE} for x in ref_rows]
    ours, ref = _weights(out / "final.safetensors"), _weights(reference_run / "final.safetensors")
    assert ours.keys() == ref.keys()
    for k in ref:
        assert torch.equal(ours[k], ref[k]), f"weights {k} differ from the uninterrupted run"
    leftovers = sorted(p.name for p in out.iterdir() if p.name.endswith(".tmp"))
    assert not leftovers or all(p.startswith(".last.pt.") for p in leftovers), leftovers


def test_resume_after_a_row_cut_by_sigkill(tmp_path):
    """SIGKILL can land inside ``CSVLog.write`` and leave a partial last row in episodes.csv: the
    resume drops rows a kill cut short."""
    out = tmp_path / "run"
    _kill_after_first_rl_checkpoint(out)
    with open(out / "episodes.csv", "a") as f:
        f.write("rl")  # what a write cut after two bytes leaves
    _run(out)
    assert [int(x["episode"]) for x in _rl_rows(out)] == list(range(RL_EPISODES))
