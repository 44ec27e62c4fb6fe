"""The trainer's typed state and run folder: checkpoint dicts round-trip (also those the unsplit
trainer wrote), log rows hold hand-computed values, the CSV rewrite and the stale sweep use the
atomic writer's temporary names. Fast: no training."""

from __future__ import annotations

import csv
import math
import os

import numpy as np
import pytest
import torch
from conftest import DATA

from crowdnav_env import CrowdNavConfig
from crowdnav_env.atomic import temporary_name
from rgl_agent.training import TrainConfig
from rgl_agent.training.checkpoint import load_checkpoint
from rgl_agent.training.episodes import episode_row
from rgl_agent.training.records import STAGES, ILRow, Timing, TrainState, ValRow
from rgl_agent.training.rollout import Episode
from rgl_agent.training.run_folder import EPISODE_FIELDS, CSVLog, RunFolder
from rgl_agent.training.trainer import EPISODE_FIELDS as TRAINER_EPISODE_FIELDS
from rgl_agent.training.trainer import IL_FIELDS, VAL_FIELDS

MAIN_CHECKPOINT = DATA / "run_stopped_mid_rl" / "last.pt"


def test_csv_columns_are_the_ones_the_logs_always_had():
    assert EPISODE_FIELDS is TRAINER_EPISODE_FIELDS
    assert EPISODE_FIELDS == ["phase", "episode", "seed", "epsilon", "event", "steps", "return_t0", "avg_return",
                              "kept", "value_loss", "motion_loss", "memory", "wall_s"]
    assert IL_FIELDS == ["epoch", "value_loss", "motion_loss", "samples", "updates", "wall_s"]
    assert VAL_FIELDS == ["rl_episode", "success", "collision", "timeout", "extra_time", "avg_return", "max_diff",
                          "best", "wall_s"]


def test_state_and_timing_of_a_checkpoint_from_the_unsplit_trainer_round_trip_exactly():
    ck = load_checkpoint(MAIN_CHECKPOINT)
    state, timing = TrainState.from_dict(ck["state"]), Timing.from_dict(ck["timing"])
    assert state.stage == "rl" and state.rl_episodes == 2 and state.il_epoch == 3
    assert state.to_dict() == ck["state"] and list(state.to_dict()) == list(ck["state"])  # same keys, same order
    assert timing.to_dict() == ck["timing"] and list(timing.to_dict()) == list(ck["timing"])


def test_state_reads_by_name_like_the_dict_it_replaced_and_rejects_unknown_names():
    st = TrainState(stage="done", rl_episodes=6)
    assert st["stage"] == "done" and st["rl_episodes"] == 6 and st["best_val"] == -math.inf
    with pytest.raises(KeyError, match="'episodes' is not a training counter; valid are"):
        _ = st["episodes"]


def test_state_to_dict_gives_plain_floats_and_from_dict_fills_missing_counters():
    st = TrainState(best_val=np.float64(0.25))
    d = st.to_dict()
    assert type(d["best_val"]) is float and d["best_val"] == 0.25
    assert TrainState.from_dict({"stage": "rl"}) == TrainState(stage="rl")  # a checkpoint older than a counter
    assert Timing.from_dict({"il_steps": 7}) == Timing(il_steps=7)


def test_bad_checkpoint_state_raises_naming_the_bad_value():
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['rl_epsiodes'\]; valid are \['stage'"):
        TrainState.from_dict({"stage": "rl", "rl_epsiodes": 3})
    with pytest.raises(ValueError, match=r"stage must be one of \['start', 'il_collected', 'rl', 'done'\], got 'il'"):
        TrainState.from_dict({"stage": "il"})
    with pytest.raises(ValueError, match=r"timing has unknown key\(s\) \['gpu_s'\]"):
        Timing.from_dict({"gpu_s": 1.0})
    assert [TrainState(stage=s).stage_rank for s in STAGES] == [0, 1, 2, 3]


def test_timing_report_rates_are_the_totals_divided_and_none_where_nothing_ran():
    r = Timing(il_episodes=10, il_collect_s=2.0, rl_updates=4, rl_update_s=0.01).report()
    assert r["il_collect_episodes_per_s"] == 5.0
    assert r["rl_ms_per_update"] == pytest.approx(2.5)
    assert r["rl_episodes_per_s"] == 0.0  # 0 episodes in 0.01 s
    assert r["rl_collect_episodes_per_s"] is None and r["il_ms_per_update"] is None  # 0 / 0
    assert r["il_episodes"] == 10


def test_episode_row_holds_the_discounted_returns_and_writes_empty_cells_for_none():
    e = Episode(seed=11, rewards=[0.1, 0.2], event="success")
    row = episode_row("il", 3, e, None, True, 0.9, memory=40, t0=0.0)
    assert row.return_t0 == pytest.approx(0.1 + 0.9 * 0.2)  # G_0 = r_0 + gamma r_1
    assert row.avg_return == pytest.approx((0.28 + 0.2) / 2)  # mean of G_0 = 0.28, G_1 = 0.2
    cells = row.as_row()
    assert list(cells) == EPISODE_FIELDS
    assert cells["epsilon"] == "" and cells["value_loss"] == "" and cells["kept"] == 1 and cells["memory"] == 40
    empty = episode_row("rl", 0, Episode(seed=1), 0.5, False, 0.9, memory=0, t0=0.0)
    assert (empty.return_t0, empty.avg_return, empty.as_row()["kept"]) == (0.0, 0.0, 0)


def test_csv_log_formats_floats_to_six_digits_and_val_rows_take_only_their_metrics(tmp_path):
    log = CSVLog(tmp_path / "val.csv", VAL_FIELDS)
    summary = {"success": 0.5, "collision": 0.25, "timeout": 0.25, "extra_time": 1.23456789, "avg_return": 0.123456789,
               "max_diff": 2.0, "path_length": 9.0}
    log.write([ValRow.of(8, summary, True, 0.5)])
    log.write([ILRow(epoch=0, value_loss=0.5, motion_loss=0.0, samples=85, updates=6, wall_s=1.0)])  # other columns
    with open(tmp_path / "val.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert rows[0] == {"rl_episode": "8", "success": "0.5", "collision": "0.25", "timeout": "0.25",
                       "extra_time": "1.23457", "avg_return": "0.123457", "max_diff": "2", "best": "1", "wall_s": "0.5"}
    assert rows[1]["success"] == "" and rows[1]["wall_s"] == "1"


def test_csv_keep_rewrites_through_the_atomic_writer(tmp_path, monkeypatch):
    log = CSVLog(tmp_path / "il.csv", IL_FIELDS)
    log.write([ILRow(epoch=i, value_loss=0.5, motion_loss=0.0, samples=85, updates=6, wall_s=1.0) for i in range(3)])
    before = (tmp_path / "il.csv").read_bytes()

    def failing_replace(a, b):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", failing_replace)
    with pytest.raises(OSError, match="disk full"):
        log.keep(lambda r: int(r["epoch"]) < 1)
    assert (tmp_path / "il.csv").read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["il.csv"]
    monkeypatch.undo()
    log.keep(lambda r: int(r["epoch"]) < 1)
    with open(tmp_path / "il.csv", newline="") as f:
        assert [r["epoch"] for r in csv.DictReader(f)] == ["0"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["il.csv"]


def test_opening_a_run_folder_sweeps_the_atomic_writers_leftover_temporary_files(tmp_path):
    cfg = TrainConfig(method="rgl-linear", env=CrowdNavConfig(human_num=3))
    out = tmp_path / "run"
    RunFolder(out, cfg)
    leftovers = [temporary_name(out / "last.pt"), temporary_name(out / "episodes.csv"), out / ".last.pt.99999.tmp"]
    for p in leftovers:
        assert p.name.startswith(".") and p.name.endswith(".tmp")
        p.write_bytes(b"half a file")
    keep = out / "notes.tmp"  # not hidden: not a temporary file of the atomic writer
    keep.write_text("mine")
    folder = RunFolder(out, cfg)
    assert not any(p.exists() for p in leftovers) and keep.exists()
    assert folder.load_checkpoint() is None


def test_run_folder_checkpoint_round_trips(tmp_path):
    folder = RunFolder(tmp_path / "run", TrainConfig(method="rgl-linear", env=CrowdNavConfig(human_num=3)))
    payload = {"state": TrainState(stage="rl", rl_episodes=4).to_dict(), "w": torch.arange(3.0)}
    folder.save_checkpoint(payload, Timing().report())
    ck = folder.load_checkpoint()
    assert TrainState.from_dict(ck["state"]).rl_episodes == 4 and torch.equal(ck["w"], torch.arange(3.0))
    assert (tmp_path / "run" / "timing.json").is_file()
    assert not [p for p in (tmp_path / "run").iterdir() if p.name.endswith(".tmp")]
