"""The example scripts run as documented (on tiny settings) and reject bad arguments by name."""

from __future__ import annotations

import runpy

import pytest
from conftest import REPO

EXAMPLES = REPO / "examples"


def _script(name: str) -> dict:
    return runpy.run_path(str(EXAMPLES / name))


def test_evaluate_pretrained_runs_the_protocol_and_sb3(capsys):
    main = _script("evaluate_pretrained.py")["main"]
    assert main(["--methods", "rgl-linear", "--episodes", "3", "--sb3-episodes", "2"]) == 0
    out = capsys.readouterr().out
    assert "The paper's protocol, first 3 test seeds:" in out
    assert "rgl-linear         seed 0: success" in out and "extra time" in out
    assert "SB3 evaluate_policy, 2 episodes:" in out and "seed 0: 2 episodes, success" in out


@pytest.mark.parametrize("argv, message", [
    (["--episodes", "501"], "--episodes must be in 1..500"),
    (["--sb3-episodes", "0"], "--sb3-episodes must be >= 1"),
    (["--methods", "lm-sarl-linear", "--seed", "99"], "--seed 99: lm-sarl-linear ships training seeds"),
])
def test_evaluate_pretrained_rejects_bad_arguments(argv, message, capsys):
    main = _script("evaluate_pretrained.py")["main"]
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2 and message in capsys.readouterr().err


def test_train_short_trains_resumes_and_refuses_other_settings(tmp_path, capsys):
    main = _script("train_short.py")["main"]
    out = tmp_path / "run"
    argv = ["--method", "rgl-linear", "--il-episodes", "6", "--il-epochs", "1", "--rl-episodes", "2",
            "--val-episodes", "3", "--test-episodes", "2", "--out", str(out), "--no-progress"]
    assert main(argv) == 0
    first = capsys.readouterr().out
    assert f"run folder {out}: best validation average return" in first
    assert "rgl-linear (this run)" in first and "rgl-linear (shipped, seed 0)" in first
    for name in ("config.json", "il.csv", "episodes.csv", "val.csv", "last.pt", "best.safetensors"):
        assert (out / name).is_file(), name
    episodes_before = (out / "episodes.csv").read_text()

    assert main(argv) == 0  # the same arguments: the finished run is resumed, nothing is retrained
    assert (out / "episodes.csv").read_text() == episodes_before
    assert "rgl-linear (this run)" in capsys.readouterr().out

    with pytest.raises(SystemExit) as e:  # other settings on the same folder
        main([*argv[:3], "7", *argv[4:]])
    assert e.value.code == 2 and "holds a run with other settings" in capsys.readouterr().err


def test_train_short_rejects_a_bad_setting_by_name(tmp_path, capsys):
    main = _script("train_short.py")["main"]
    with pytest.raises(SystemExit) as e:
        main(["--il-episodes", "-1", "--out", str(tmp_path / "x")])
    assert e.value.code == 2 and "il_episodes must be an integer >= 0, got -1" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
