"""The one atomic writer: concurrent writers of one path all succeed; a failed write leaves the
old file and no temporary file."""

from __future__ import annotations

import concurrent.futures as cf
import os

import pytest

from crowdnav_env.atomic import atomic_open, atomic_path, atomic_write, temporary_name


def test_temporary_names_differ_per_call_and_keep_the_target_hidden(tmp_path):
    target = tmp_path / "summary.json"
    names = {temporary_name(target) for _ in range(100)}
    assert len(names) == 100
    assert all(n.parent == tmp_path and n.name.startswith(".summary.") and n.name.endswith(".json.tmp") for n in names)
    assert temporary_name(tmp_path / "a.mp4", keep_suffix=True).suffix == ".mp4"


def test_sixteen_threads_writing_one_path_all_succeed_and_leave_one_whole_file(tmp_path):
    target = tmp_path / "summary.json"
    payloads = [(str(i) * 100_000).encode() for i in range(16)]
    with cf.ThreadPoolExecutor(16) as pool:
        list(pool.map(lambda p: atomic_write(target, p), payloads))
    assert target.read_bytes() in payloads
    assert os.listdir(tmp_path) == ["summary.json"]


def test_an_exception_inside_atomic_open_keeps_the_old_file(tmp_path):
    target = tmp_path / "table.md"
    atomic_write(target, "old\n")
    with pytest.raises(RuntimeError, match="boom"):
        with atomic_open(target, "w") as f:
            f.write("new and half")
            raise RuntimeError("boom")
    assert target.read_text() == "old\n" and os.listdir(tmp_path) == ["table.md"]


def test_atomic_path_replaces_the_target_only_on_success(tmp_path):
    target = tmp_path / "episode.gif"
    with atomic_path(target) as tmp:
        tmp.write_bytes(b"GIF89a")
    assert target.read_bytes() == b"GIF89a"
    with pytest.raises(ValueError):
        with atomic_path(target) as tmp:
            tmp.write_bytes(b"partial")
            raise ValueError("encoder failed")
    assert target.read_bytes() == b"GIF89a" and os.listdir(tmp_path) == ["episode.gif"]


def test_atomic_open_refuses_modes_other_than_write(tmp_path):
    with pytest.raises(ValueError, match=r"mode must be 'w' or 'wb', got 'a'"):
        with atomic_open(tmp_path / "x", "a"):
            pass
