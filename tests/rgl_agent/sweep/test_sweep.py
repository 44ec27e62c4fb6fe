"""crowdnav-sweep: grid validation, a tiny sweep on a real local Ray (2 CPUs), resume, retries,
the gathered table against hand-run trials, and Ray evaluation against the local runner."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO

from rgl_agent.sweep import DONE_MARKER, GridError, SweepGrid, run_sweep
from rgl_agent.sweep.cli import build_parser, grid_from_args, main
from rgl_agent.sweep.grid import load_grid_file
from rgl_agent.sweep.trial import train_run_folder
from rgl_agent.training.config import TrainConfig
from rgl_agent.training.trainer import Trainer

ROOT = REPO

#: a schedule of seconds: 2 IL demos, 1 IL epoch, 4 RL episodes in 2 rounds, 2 validation episodes
TINY = {"il_episodes": 2, "il_epochs": 1, "rl_episodes": 4, "num_envs": 2, "val_episodes": 2, "train_batches": 2,
        "batch_size": 8, "async_collection": False, "env.time_limit": 8.0}
TINY_ARGS = ["--set"] + [f"{k}={json.dumps(v)}" for k, v in TINY.items()]
EVAL = {"split": "val", "episodes": 3, "checkpoint": "best"}


def tiny_grid(methods=("rgl-linear", "mp-rgl-onestep"), seeds=(0, 1), **extra) -> SweepGrid:
    return SweepGrid.from_mapping({"methods": list(methods), "seeds": list(seeds), "settings": {**TINY, **extra},
                                   "eval": EVAL})


def parse(*argv: str) -> SweepGrid:
    return grid_from_args(build_parser().parse_args(["--out", "unused", *argv]))


# ---------------------------------------------------------------------------------------------- grid parsing
def test_cli_list_values_expand_into_the_cross_product_of_methods_seeds_and_settings():
    grid = parse("--methods", "rgl-linear", "lm-sarl-linear", "--seeds", "0", "3",
                 "--set", "il_episodes=10", "--set", "rl_episodes=[20, 40]", "env.human_num=7")
    trials = grid.trials()
    assert len(trials) == 2 * 2 * 2
    assert [(t.method, t.seed, t.config.rl_episodes) for t in trials[:4]] == [
        ("rgl-linear", 0, 20), ("rgl-linear", 3, 20), ("rgl-linear", 0, 40), ("rgl-linear", 3, 40)]
    assert all(t.config.il_episodes == 10 and t.config.env.human_num == 7 for t in trials)
    assert trials[0].label == "rgl-linear (rl_episodes=20)"  # only the varying setting names the row
    settings = {"env.human_num": 7, "il_episodes": 10, "rl_episodes": 20}
    digest = hashlib.sha256(json.dumps(settings, sort_keys=True, separators=(",", ":")).encode()).hexdigest()[:8]
    assert trials[0].name == f"rgl-linear__seed0__{digest}"


def test_json_grid_file_gives_the_same_trials_as_the_command_line(tmp_path):
    path = tmp_path / "grid.json"
    path.write_text(json.dumps({"methods": ["rgl-linear"], "seeds": [0, 1],
                                "settings": {"il_episodes": 10, "rl_lr": [0.001, 0.01], "env": {"human_num": 7}}}))
    from_file = parse("--grid", str(path))
    from_cli = parse("--methods", "rgl-linear", "--seeds", "0", "1", "--set", "il_episodes=10", "rl_lr=[0.001, 0.01]",
                     "env.human_num=7")
    assert [t.name for t in from_file.trials()] == [t.name for t in from_cli.trials()]
    assert [t.config for t in from_file.trials()] == [t.config for t in from_cli.trials()]
    assert parse("--grid", str(path), "--seeds", "4").seeds == (4,)  # options override the file


def test_yaml_grid_file_gives_the_same_trials_as_its_json_twin(tmp_path):
    pytest.importorskip("yaml")
    grid = {"methods": ["rgl-linear"], "seeds": [0, 1], "settings": {"rl_episodes": [20, 40], "env.human_num": 7}}
    (tmp_path / "grid.json").write_text(json.dumps(grid))
    (tmp_path / "grid.yml").write_text("methods: [rgl-linear]\nseeds: [0, 1]\nsettings:\n  rl_episodes: [20, 40]\n"
                                       "  env.human_num: 7\n")
    assert parse("--grid", str(tmp_path / "grid.yml")) == parse("--grid", str(tmp_path / "grid.json"))


def test_an_int_for_a_float_setting_names_the_same_trial_as_the_float():
    assert parse("--methods", "rgl-linear", "--seeds", "0", "--set", "rl_lr=1").trials()[0].name == \
        parse("--methods", "rgl-linear", "--seeds", "0", "--set", "rl_lr=1.0").trials()[0].name


def test_yaml_grid_without_pyyaml_raises_an_error_naming_pyyaml_and_json(tmp_path, monkeypatch):
    path = tmp_path / "grid.yaml"
    path.write_text("methods: [rgl-linear]\nseeds: [0]\n")
    monkeypatch.setitem(sys.modules, "yaml", None)
    with pytest.raises(GridError, match="pyyaml is not installed.*JSON"):
        load_grid_file(path)


@pytest.mark.parametrize(("argv", "message"), [
    (["--methods", "sarl", "--seeds", "0"], "unknown method 'sarl'; valid methods are"),
    (["--methods", "rgl-linear", "--seeds", "0", "--set", "il_epsiodes=3"], "unknown setting 'il_epsiodes'; valid"),
    (["--methods", "rgl-linear", "--seeds", "0", "--set", "il_episodes=ten"], "il_episodes: expected int, got 'ten'"),
    (["--methods", "rgl-linear", "--seeds", "0", "--set", "async_collection=1"], "async_collection: expected bool"),
    (["--methods", "rgl-linear", "--seeds", "0", "--set", "rl_episodes=[]"], "empty grid: rl_episodes has no values"),
    (["--methods", "rgl-linear", "--seeds", "0", "0"], "duplicate trials: value 0 appears twice in seeds"),
    (["--methods", "rgl-linear", "--seeds", "0", "--set", "rl_lr=[0.001, 1e-3]"], "duplicate trials: value 0.001"),
    (["--methods", "rgl-linear", "--seeds", "0", "--set", "graph_init=orthogonal"], "graph_init must be one of"),
    (["--methods", "rgl-linear", "--seeds", "0", "--set", "seed=3"], "use seeds (--seeds) instead"),
    (["--methods", "rgl-linear"], "a grid needs methods and seeds"),
])
def test_a_bad_grid_fails_with_one_error_line_and_exit_code_2_before_any_ray_work(argv, message, tmp_path, capsys,
                                                                                  monkeypatch):
    import rgl_agent.sweep.ray_backend as backend

    def no_ray(*a, **k):
        raise AssertionError("Ray was started for a bad grid")

    monkeypatch.setattr(backend, "init_ray", no_ray)
    assert main(["--out", str(tmp_path / "sweep"), *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("crowdnav-sweep: error: ") and message in err[0], err
    assert not (tmp_path / "sweep").exists()


def test_importing_rgl_agent_never_imports_ray_and_a_missing_ray_names_the_distributed_extra(tmp_path):
    code = (
        "import sys\n"
        "import rgl_agent, rgl_agent.sweep, rgl_agent.sweep.cli, rgl_agent.sweep.ray_backend\n"
        "assert 'ray' not in sys.modules, 'ray was imported'\n"
        "sys.modules['ray'] = None\n"
        f"sys.exit(rgl_agent.sweep.cli.main(['--out', {str(tmp_path)!r}, '--methods', 'rgl-linear', '--seeds', '0']))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], check=False, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert "pip install 'crowdnav-rgl[distributed]'" in r.stderr


# ---------------------------------------------------------------------------------------------- on a real local Ray
@pytest.fixture(scope="module")
def ray_local():
    """A local Ray instance with 2 CPUs, started as crowdnav-sweep starts one."""
    pytest.importorskip("ray", reason='the sweep tests need Ray: pip install "crowdnav-rgl[distributed]"')
    from rgl_agent.sweep.ray_backend import init_ray, require_ray

    ray = require_ray()
    started = init_ray(num_cpus=2)
    yield ray
    if started:
        ray.shutdown()


@pytest.fixture(scope="module")
def sweep_2x2(ray_local, tmp_path_factory):
    """The 2 methods x 2 seeds tiny sweep, trained and evaluated once for the module."""
    out = tmp_path_factory.mktemp("sweep")
    grid = tiny_grid()
    events = []
    report = run_sweep(grid, out, "both", on_event=lambda name, line: events.append((name, line)))
    return grid, out, report, events


def _files(folder: Path) -> dict[str, tuple[int, int]]:
    return {str(p.relative_to(folder)): (p.stat().st_mtime_ns, p.stat().st_size) for p in sorted(folder.rglob("*"))}


def test_tiny_2x2_sweep_trains_every_trial_and_writes_the_table(sweep_2x2):
    grid, out, report, events = sweep_2x2
    assert report["failed"] == []
    for t in grid.trials():
        entry = report["trials"][t.name]
        assert entry["train"]["status"] == "done" and entry["train"]["attempts"] == 1 and entry["evaluated"]
        assert (out / t.name / DONE_MARKER).is_file() and (out / t.name / "final.safetensors").is_file()
        assert TrainConfig.load(out / t.name / "config.json") == t.config
        assert [line for name, line in events if name == t.name][-1].startswith("done in")
    assert {"table.md", "table.json", "episodes.json", "sweep.json"} <= {p.name for p in out.iterdir()}
    rows = report["table"]["tables"][0]["rows"]
    assert sorted(rows) == ["mp-rgl-onestep", "rgl-linear"]
    assert all(r["train_seeds"] == 2 and sorted(r["per_seed"]) == ["0", "1"] for r in rows.values())
    assert json.loads((out / "sweep.json").read_text())["trials"] == report["trials"]


def test_gathered_table_equals_the_table_of_the_same_trials_trained_and_evaluated_by_hand(sweep_2x2, tmp_path):
    import crowdnav_env
    from rgl_agent.evaluation import PolicySpec, evaluate_specs
    from rgl_agent.evaluation.table import aggregate, markdown_table

    grid, out, report, _ = sweep_2x2
    specs = []
    for t in grid.trials():
        Trainer(t.config, tmp_path / t.name, progress=False).learn()
        assert ((tmp_path / t.name / "final.safetensors").read_bytes()
                == (out / t.name / "final.safetensors").read_bytes())
        specs.append(PolicySpec(t.method, label=t.label, checkpoint=str(tmp_path / t.name / "best.safetensors"),
                                train_seed=t.seed))
    env_kwargs = report["table"]["tables"][0]["meta"]["env_kwargs"]
    evaluations = evaluate_specs(specs, env_kwargs, crowdnav_env.benchmark_seeds("val")[:3], workers=1)
    records = [r for e in evaluations for r in e.records]
    by_hand = aggregate(records, crowdnav_env.CrowdNavConfig.from_kwargs(**env_kwargs))
    assert json.dumps(by_hand, sort_keys=True) == json.dumps(report["table"]["tables"][0]["rows"], sort_keys=True)
    table_rows = [ln for ln in (out / "table.md").read_text().splitlines() if ln.startswith("| ")]
    meta = {**report["table"]["tables"][0]["meta"]}
    assert [ln for ln in markdown_table(by_hand, meta).splitlines() if ln.startswith("| ")] == table_rows


def test_rerun_skips_finished_trials_untouched_and_resumes_an_unfinished_one(sweep_2x2):
    grid, out, _, _ = sweep_2x2
    before = {t.name: _files(out / t.name) for t in grid.trials()}
    bigger = tiny_grid(seeds=(0, 1, 2))
    interrupted = next(t for t in bigger.trials() if t.method == "rgl-linear" and t.seed == 2)
    stopped = Trainer(interrupted.config, out / interrupted.name, progress=False).learn(stop_after_s=0.0)
    assert stopped.stopped_early and stopped.state["rl_episodes"] == 2  # one round of two, checkpointed
    events = []
    report = run_sweep(bigger, out, "train", on_event=lambda name, line: events.append((name, line)))
    assert {t.name: _files(out / t.name) for t in grid.trials()} == before
    for name in before:
        assert report["trials"][name]["train"]["status"] == "skipped"
    resumed = report["trials"][interrupted.name]["train"]
    assert resumed["status"] == "done" and resumed["resumed"] is True
    assert (interrupted.name, "submitted (attempt 1, resuming)") in events
    timing = json.loads((out / interrupted.name / "timing.json").read_text())
    assert timing["il_episodes"] == 2 and timing["rl_episodes"] == 4  # demonstrations not collected twice


def _fail_first_attempt(config, folder, stop_after_s):
    """A train_fn whose first attempt per run folder raises (a two-line message), then trains."""
    mark = Path(folder).with_name(Path(folder).name + ".failed_once")  # beside: the run folder holds runs only
    if not mark.exists():
        mark.write_text("1")
        raise RuntimeError("injected failure\nsecond line of the injected failure")
    return train_run_folder(config, folder, stop_after_s)


def test_a_failing_attempt_is_retried_and_the_trial_then_finishes(ray_local, tmp_path):
    grid = tiny_grid(methods=("rgl-linear",), seeds=(7,))
    events = []
    module = sys.modules[__name__]  # the workers cannot import this test module: send its function by value
    ray_local.cloudpickle.register_pickle_by_value(module)
    try:
        report = run_sweep(grid, tmp_path, "train", retries=1, train_fn=_fail_first_attempt,
                           on_event=lambda name, line: events.append(line))
    finally:
        ray_local.cloudpickle.unregister_pickle_by_value(module)
    (name,) = report["trials"]
    assert report["trials"][name]["train"]["status"] == "done" and report["trials"][name]["train"]["attempts"] == 2
    assert "attempt 1 failed: RuntimeError: second line of the injected failure; retrying" in events
    assert report["failed"] == []


def test_a_trial_that_always_fails_is_retried_n_times_reported_and_exits_1(ray_local, tmp_path, capsys):
    grid = tiny_grid(methods=("rgl-linear",), seeds=(5,))
    (trial,) = grid.trials()
    (tmp_path / trial.name).mkdir()
    TrainConfig(method="rgl-linear", seed=5, il_episodes=3).save(tmp_path / trial.name / "config.json")  # another run
    rc = main(["--out", str(tmp_path), "--methods", "rgl-linear", "--seeds", "5", *TINY_ARGS,
               "--eval-split", "val", "--eval-episodes", "3", "--retries", "2"])
    assert rc == 1
    captured = capsys.readouterr()
    assert f"crowdnav-sweep: FAILED {trial.name} (3 attempt(s)): RunFolderError: " in captured.out
    report = json.loads((tmp_path / "sweep.json").read_text())
    assert [(f["trial"], f["attempts"]) for f in report["failed"]] == [(trial.name, 3)]
    assert "holds a run with other settings" in report["failed"][0]["error"]
    assert report["table"] is None


def test_eval_stage_reports_untrained_trials_as_not_trained_and_writes_no_table(ray_local, tmp_path):
    grid = tiny_grid(methods=("rgl-linear",), seeds=(3,))
    report = run_sweep(grid, tmp_path, "eval")
    assert [(f["trial"], f["attempts"]) for f in report["failed"]] == [(grid.trials()[0].name, 0)]
    assert report["failed"][0]["error"].startswith("not trained")
    assert report["table"] is None and not (tmp_path / "table.md").exists()


def test_ray_evaluation_equals_local_evaluation_record_for_record(sweep_2x2):
    import crowdnav_env
    from rgl_agent.evaluation import PolicySpec, evaluate_specs

    grid, out, _, _ = sweep_2x2
    trial = grid.trials()[0]
    specs = [PolicySpec("orca", policy_kwargs={"safety_margin": 0.1}, env_overrides={"action_type": "continuous"}),
             PolicySpec(trial.method, checkpoint=str(out / trial.name / "final.safetensors"), train_seed=trial.seed)]
    env_kwargs = {"human_num": 5, "time_limit": 8.0}
    seeds = crowdnav_env.benchmark_seeds("val")[:30]  # two chunks of the runner (25 + 5)
    done = []
    on_ray = [r for e in evaluate_specs(specs, env_kwargs, seeds, backend="ray", progress=done.append)
              for r in e.records]
    local = [r for e in evaluate_specs(specs, env_kwargs, seeds, workers=1) for r in e.records]
    assert sorted(done) == [5, 5, 25, 25]
    strip = [{k: v for k, v in r.items() if k != "decision_ms_batched"} for r in on_ray]
    assert strip == [{k: v for k, v in r.items() if k != "decision_ms_batched"} for r in local]
    assert len(strip) == 60 and [r["seed"] for r in strip[:30]] == seeds




def test_ray_runs_a_whole_suite_in_one_run_with_the_local_records_and_fills_the_chunk_store(ray_local, tmp_path):
    import crowdnav_env
    from rgl_agent.evaluation import ChunkStore, PolicySpec
    from rgl_agent.evaluation.suite import World, run_suite

    specs = [PolicySpec("orca", env_overrides={"action_type": "continuous"})]
    worlds = (World("circle, 2 humans", "CrowdCircle-v0", {"human_num": 2}), World("corridor", "CrowdCorridor-v0"))
    seeds = crowdnav_env.benchmark_seeds("val")[:3]
    done = []
    on_ray = run_suite(specs, worlds, seeds, backend="ray", progress=done.append, store=ChunkStore(tmp_path))
    local = run_suite(specs, worlds, seeds, workers=1)
    assert done == [3, 3] and len(ChunkStore(tmp_path).files()) == 2
    strip = [{k: v for k, v in r.items() if k != "decision_ms_batched"} for r in on_ray["records"]]
    assert strip == [{k: v for k, v in r.items() if k != "decision_ms_batched"} for r in local["records"]]
    assert json.dumps(on_ray["rows"], sort_keys=True) == json.dumps(local["rows"], sort_keys=True)


def test_a_sweep_killed_mid_way_resumes_to_the_table_of_the_uninterrupted_one(sweep_2x2, tmp_path):
    """The 2 x 2 sweep run by the command in its own process group, SIGKILLed (driver, Ray and
    trials) as soon as its first trial is done, then run again: the finished trial is skipped, the
    others resume or start, and the gathered table equals the uninterrupted sweep's."""
    import os
    import signal
    import time

    _, _, report, _ = sweep_2x2
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "rgl_agent.sweep", "--out", str(out), "--methods", "rgl-linear", "mp-rgl-onestep",
           "--seeds", "0", "1", *TINY_ARGS, "--eval-split", "val", "--eval-episodes", "3", "--num-cpus", "2",
           "--cpus-per-trial", "1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and proc.poll() is None and not list(out.glob(f"*/{DONE_MARKER}")):
        time.sleep(0.1)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert list(out.glob(f"*/{DONE_MARKER}")) and not (out / "table.json").exists(), "not killed mid-way"
    rerun = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr[-2000:]
    assert "skipped (finished before)" in rerun.stderr + rerun.stdout, rerun.stderr[-2000:]
    rows = json.loads((out / "table.json").read_text())["tables"][0]["rows"]
    assert json.dumps(rows, sort_keys=True) == json.dumps(report["table"]["tables"][0]["rows"], sort_keys=True)
