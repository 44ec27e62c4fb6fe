"""Every console command answers bad input with one stderr line that names it, and exit code 2."""

from __future__ import annotations

import subprocess
import sys

import pytest

from rgl_agent.evaluation.cli import main as bench_main
from rgl_agent.training.cli import main as train_main
from rgl_agent.viz.cli import main as render_main

COMMANDS = {"crowdnav-bench": bench_main, "crowdnav-render": render_main, "crowdnav-train": train_main}

BAD_INPUT = [
    ("crowdnav-bench", ["--human-num", "-3"], "-3"),
    ("crowdnav-bench", ["--human-num", "many"], "many"),
    ("crowdnav-bench", ["--episodes", "0"], "0"),
    ("crowdnav-bench", ["--episodes", "501"], "501"),
    ("crowdnav-bench", ["--workers", "0"], "0"),
    ("crowdnav-bench", ["--methods", "sarl"], "sarl"),
    ("crowdnav-bench", ["--env", "CrowdMoon-v0"], "CrowdMoon-v0"),
    ("crowdnav-bench", ["--set", "time_step"], "time_step"),
    ("crowdnav-bench", ["--set", "colour=3"], "colour"),
    ("crowdnav-bench", ["--set", "time_limit=-1"], "time_limit"),
    ("crowdnav-bench", ["--train-seeds", "-1"], "-1"),
    ("crowdnav-bench", ["--train-seeds", "7", "--methods", "rgl-linear"], "seed 7"),
    ("crowdnav-bench", ["--orca-margins", "-0.5", "--methods", "orca"], "-0.5"),
    ("crowdnav-bench", ["--checkpoint", "rgl-linear=/no/such.safetensors"], "/no/such.safetensors"),
    ("crowdnav-bench", ["--checkpoint", "sarl=x.safetensors"], "sarl"),
    ("crowdnav-bench", ["--out", "/sys/x"], "/sys/x"),
    ("crowdnav-bench", ["--backend", "dask"], "dask"),
    ("crowdnav-render", ["--method", "orca", "--seed", "-1", "--out", "{tmp}/a.png"], "-1"),
    ("crowdnav-render", ["--method", "sarl", "--out", "{tmp}/a.png"], "sarl"),
    ("crowdnav-render", ["--method", "orca", "--out", "/sys/x/a.png"], "/sys/x"),
    ("crowdnav-render", ["--method", "orca", "--out", "{tmp}"], "{tmp}"),
    ("crowdnav-render", ["--method", "rgl-linear", "--checkpoint", "/no/such.safetensors", "--out", "{tmp}/a.png"],
     "/no/such.safetensors"),
    ("crowdnav-render", ["--method", "rgl-linear", "--train-seed", "9", "--out", "{tmp}/a.png"], "seed 9"),
    ("crowdnav-render", ["--method", "orca", "--out", "{tmp}/a.mp4", "--kind", "video", "--size", "3"], "3"),
    ("crowdnav-render", ["--method", "orca", "--out", "{tmp}/a.png", "--fps", "0"], "--fps"),
    ("crowdnav-render", ["--method", "orca", "--kind", "heatmap", "--out", "{tmp}/a.png"], "planning policy"),
    ("crowdnav-render", ["--method", "orca", "--out", "{tmp}/a.txt", "--kind", "video"], "a.txt"),
    ("crowdnav-train", ["--method", "sarl", "--out", "{tmp}/r"], "sarl"),
    ("crowdnav-train", ["--method", "rgl-linear"], "--out"),
    ("crowdnav-train", ["--method", "rgl-linear", "--out", "{tmp}/r", "--rl-episodes", "-5"], "rl_episodes"),
    ("crowdnav-train", ["--method", "rgl-linear", "--out", "{tmp}/r", "--env", "{{"], "--env"),
    ("crowdnav-train", ["--method", "rgl-linear", "--out", "{tmp}/r", "--env", '{"human_num": -1}'], "human_num"),
    ("crowdnav-train", ["--method", "rgl-linear", "--out", "/sys/x"], "/sys/x"),
    ("crowdnav-train", ["--method", "rgl-linear", "--out", "{tmp}/r", "--gamma", "x"], "x"),
]


@pytest.mark.parametrize("command, argv, named", BAD_INPUT, ids=[f"{c} {' '.join(a)}" for c, a, _ in BAD_INPUT])
def test_bad_input_gives_one_line_naming_it_and_exit_code_2(command, argv, named, tmp_path, capsys):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    named = named.replace("{tmp}", str(tmp_path))
    try:
        code = COMMANDS[command](argv)
    except SystemExit as e:  # argparse's own errors
        code = e.code
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1, err
    assert err[0].startswith(f"{command}: error: ") and named in err[0], err[0]


@pytest.mark.parametrize("argv", [["crowdnav-bench", "--human-num", "-3"],
                                  ["crowdnav-render", "--method", "orca", "--seed", "-1", "--out", "x.png"]])
def test_the_installed_command_prints_no_traceback(argv, tmp_path):
    module = {"crowdnav-bench": "rgl_agent.evaluation.cli", "crowdnav-render": "rgl_agent.viz.cli"}[argv[0]]
    entry = f"import sys; from {module} import main; sys.argv[0] = {argv[0]!r}; raise SystemExit(main())"
    proc = subprocess.run([sys.executable, "-c", entry, *argv[1:]], capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
