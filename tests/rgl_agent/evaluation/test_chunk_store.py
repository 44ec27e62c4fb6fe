"""The chunk store: a chunk's key holds everything that determines its records, so a changed
checkpoint or setting never reuses a stale chunk, and a damaged file is run again, not trusted."""

from __future__ import annotations

import json
import shutil

import pytest

from crowdnav_env import benchmark_seeds
from rgl_agent.evaluation import PolicySpec, evaluate_specs
from rgl_agent.evaluation.chunk_store import ChunkStore, chunk_key, file_sha256
from rgl_agent.pretrained import checkpoint_path

ORCA = PolicySpec("orca", env_overrides={"action_type": "continuous"})
SEEDS = benchmark_seeds("val")[:3]


def strip_timing(records):
    return [{k: v for k, v in r.items() if k != "decision_ms_batched"} for r in records]


def run_counting(specs, env, store):
    """The records of ``specs`` and how many chunks ran (the others came from the store)."""
    ran: list[int] = []
    evaluations = evaluate_specs(specs, env, SEEDS, workers=1, progress=ran.append, store=store)
    return [strip_timing(e.records) for e in evaluations], len(ran)


def test_a_chunk_key_fills_in_the_env_defaults_and_changes_with_every_setting_that_determines_the_records():
    key = chunk_key(ORCA, {}, SEEDS, "seeds")
    assert key == chunk_key(ORCA, {"human_num": 5}, SEEDS, "seeds")  # 5 is the default crowd
    assert key["env"]["action_type"] == "continuous" and key["policy"]["weights"] == "none"
    margin = PolicySpec("orca", policy_kwargs={"safety_margin": 0.2}, env_overrides={"action_type": "continuous"})
    others = [chunk_key(ORCA, {"human_num": 6}, SEEDS, "seeds"), chunk_key(ORCA, {}, SEEDS[:2], "seeds"),
              chunk_key(ORCA, {}, SEEDS, "legacy"), chunk_key(margin, {}, SEEDS, "seeds"),
              chunk_key(PolicySpec("orca", label="mine", env_overrides={"action_type": "continuous"}), {}, SEEDS,
                        "seeds")]
    assert all(other != key for other in others)
    shipped = chunk_key(PolicySpec("rgl-linear", train_seed=1), {}, SEEDS, "seeds")
    assert shipped["policy"]["weights"] == "sha256:" + file_sha256(checkpoint_path("rgl-linear", 1))
    assert shipped["versions"].keys() == {"crowdnav_env", "rgl_agent"}


def test_a_rewritten_checkpoint_file_does_not_reuse_the_chunks_of_its_old_weights(tmp_path):
    path = tmp_path / "policy.safetensors"
    shutil.copy(checkpoint_path("rgl-linear", 0), path)
    spec = PolicySpec("rgl-linear", checkpoint=str(path))
    store = ChunkStore(tmp_path / "chunks", resume=True)
    first, ran_first = run_counting([spec], {"human_num": 2}, store)
    again, ran_again = run_counting([spec], {"human_num": 2}, store)
    assert (ran_first, ran_again) == (1, 0) and again == first
    shutil.copy(checkpoint_path("rgl-linear", 1), path)  # same size, same path, other weights
    rewritten, ran_rewritten = run_counting([spec], {"human_num": 2}, store)
    assert ran_rewritten == 1
    shipped_seed1 = run_counting([PolicySpec("rgl-linear", train_seed=1)], {"human_num": 2}, None)[0]
    assert [{**r, "train_seed": None} for r in shipped_seed1[0]] == rewritten[0]  # the label differs, not the episodes
    assert len(store.files()) == 2


def test_a_changed_env_setting_runs_its_chunks_and_an_unchanged_one_reuses_them(tmp_path):
    store = ChunkStore(tmp_path, resume=True)
    assert run_counting([ORCA], {"human_num": 2}, store)[1] == 1
    assert run_counting([ORCA], {"human_num": 2, "time_limit": 20.0}, store)[1] == 1
    assert run_counting([ORCA], {"human_num": 2}, store)[1] == 0


@pytest.mark.parametrize("damage, why", [(lambda text: text[: len(text) // 2], "unreadable"),
                                         (lambda text: "", "unreadable"),
                                         (lambda text: text.replace('"seed": ', '"seed": 1', 1),
                                          "do not cover the chunk's seeds")])
def test_a_truncated_or_altered_chunk_file_is_not_trusted_and_its_chunk_runs_again(tmp_path, damage, why):
    store = ChunkStore(tmp_path, resume=True)
    whole, _ = run_counting([ORCA], {"human_num": 2}, store)
    (path,) = store.files()
    path.write_text(damage(path.read_text()))
    again, ran = run_counting([ORCA], {"human_num": 2}, store)
    assert ran == 1 and again == whole
    assert [(name, why in reason) for name, reason in store.rejected] == [(path.name, True)]
    assert json.loads(path.read_text())["key"] == chunk_key(ORCA, {"human_num": 2}, SEEDS, "seeds")  # rewritten


def test_a_chunk_file_holding_another_key_under_this_keys_name_is_not_trusted(tmp_path):
    store = ChunkStore(tmp_path, resume=True)
    run_counting([ORCA], {"human_num": 2}, store)
    run_counting([ORCA], {"human_num": 3}, store)
    two, three = (store.path(chunk_key(ORCA, {"human_num": n}, SEEDS, "seeds")) for n in (2, 3))
    shutil.copy(three, two)
    assert run_counting([ORCA], {"human_num": 2}, store)[1] == 1
    assert store.rejected == [(two.name, "its key differs from this chunk's")]


def test_a_store_without_resume_reuses_nothing_and_rewrites_its_chunks(tmp_path):
    run_counting([ORCA], {"human_num": 2}, ChunkStore(tmp_path, resume=True))
    fresh = ChunkStore(tmp_path, resume=False)
    assert run_counting([ORCA], {"human_num": 2}, fresh)[1] == 1 and len(fresh.files()) == 1


def test_a_store_refuses_a_resume_flag_that_is_not_a_bool_and_a_folder_that_is_a_file(tmp_path):
    with pytest.raises(ValueError, match="resume must be True or False, got 'yes'"):
        ChunkStore(tmp_path, resume="yes")  # type: ignore[arg-type]
    (tmp_path / "file").write_text("")
    with pytest.raises(NotADirectoryError, match="exists and is not a folder"):
        ChunkStore(tmp_path / "file")
