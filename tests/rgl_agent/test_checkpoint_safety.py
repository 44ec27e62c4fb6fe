"""Checkpoint safety: policy files (safetensors + JSON metadata) and training checkpoints.

- A corrupted, truncated or mismatched file (other method, other observation layout, other
  format version, bad config/settings/weights) raises ``PolicyFileError`` naming the file and the
  mismatch.
- Loading never executes code: a pickle payload renamed to ``.safetensors`` is rejected, and no
  unpickler runs during ``load_policy``; training checkpoints are read with ``weights_only=True``.
- Saving is atomic: a crash inside the writer, a failing rename or a SIGKILL mid-save leaves the
  previous file loadable, and no temporary file behind (except after SIGKILL); the bytes are
  fsync'ed before the rename.
"""

from __future__ import annotations

import json
import os
import pickle
import signal
import struct
import subprocess
import sys
import textwrap
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import REPO
from safetensors import safe_open
from safetensors.torch import save_file

import rgl_agent
from crowdnav_env.gym_env import CrowdNavEnv
from rgl_agent import PolicyFileError, load_policy
from rgl_agent.policies import MPRGLMultistepPolicy, MPRGLOnestepPolicy, ORCAPolicy

META_KEY = "rgl_agent"


# ---------------------------------------------------------------------- helpers
def make(name: str = "mp-rgl-onestep", seed: int = 0, **env_kwargs):
    env = CrowdNavEnv(**env_kwargs)
    return rgl_agent.make_policy(name, env.observation_space, env.action_space, config=env.config, seed=seed)


@pytest.fixture
def saved(tmp_path) -> Path:
    path = tmp_path / "policy.safetensors"
    make().save(path)
    return path


def read_raw(path: Path) -> tuple[dict[str, torch.Tensor], dict]:
    with safe_open(str(path), framework="pt") as f:
        return {k: f.get_tensor(k) for k in f.keys()}, json.loads(f.metadata()[META_KEY])


def write_raw(path: Path, tensors: dict[str, torch.Tensor], meta) -> Path:
    save_file(tensors, str(path), metadata={META_KEY: meta if isinstance(meta, str) else json.dumps(meta)})
    return path


def edited(src: Path, dst: Path, edit) -> Path:
    """A copy of ``src`` whose metadata dict went through ``edit`` (in place)."""
    tensors, meta = read_raw(src)
    edit(meta)
    return write_raw(dst, tensors, meta)


def data_offset(path: Path) -> int:
    (n,) = struct.unpack("<Q", path.read_bytes()[:8])
    return 8 + n


def assert_load_error(path: Path, *words: str, loader=load_policy) -> PolicyFileError:
    with pytest.raises(PolicyFileError) as info:
        loader(path)
    msg = str(info.value)
    assert str(path) in msg, f"the error does not name the file: {msg}"
    for w in words:
        assert w in msg, f"the error does not say {w!r}: {msg}"
    return info.value


def same_weights(a, b) -> bool:
    sa, sb = a.state_dict(), b.state_dict()
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


@pytest.fixture
def no_unpickling(monkeypatch):
    """Fail if anything unpickles while the test runs (load must never reach pickle)."""

    def forbidden(*args, **kwargs):
        raise AssertionError("an unpickler ran while loading a policy file")

    monkeypatch.setattr(pickle, "load", forbidden)
    monkeypatch.setattr(pickle, "loads", forbidden)
    monkeypatch.setattr(torch, "load", forbidden)


# ---------------------------------------------------------------------- baseline
@pytest.mark.parametrize("name", rgl_agent.POLICY_NAMES)
def test_round_trip(tmp_path, name, no_unpickling):
    p = make(name, seed=3)
    path = tmp_path / f"{name}.safetensors"
    p.save(path)
    q = load_policy(path)
    assert type(q) is type(p) and same_weights(p, q) and q.settings() == p.settings()
    assert sorted(x.name for x in tmp_path.iterdir()) == [path.name], "save left a temporary file"


# ---------------------------------------------------------------------- corrupt and truncated
def test_missing_file_names_it(tmp_path):
    with pytest.raises(FileNotFoundError, match=str(tmp_path / "nope.safetensors")):
        load_policy(tmp_path / "nope.safetensors")


@pytest.mark.parametrize("cut", ["empty", 1, 7, 8, 9, "mid-header", "header-end", "mid-data", "last-byte"])
def test_truncated_file(saved, cut, no_unpickling):
    data = saved.read_bytes()
    off = data_offset(saved)
    n = {"empty": 0, "mid-header": off // 2, "header-end": off, "mid-data": (off + len(data)) // 2,
         "last-byte": len(data) - 1}.get(cut, cut)
    saved.write_bytes(data[:n])
    assert_load_error(saved, "corrupt or truncated")


@pytest.mark.parametrize(
    "garbage",
    [b"\x00" * 64, os.urandom(4096), b"not a policy file at all\n", json.dumps({"format": "rgl_agent.policy"}).encode(),
     struct.pack("<Q", 2**63) + b"{}", struct.pack("<Q", 10**6) + b"{" * 100, struct.pack("<Q", 2) + b"[]"],
    ids=["zeros", "random", "text", "json", "huge-header-length", "header-past-end", "header-not-a-dict"],
)
def test_garbage_file(tmp_path, garbage, no_unpickling):
    path = tmp_path / "policy.safetensors"
    path.write_bytes(garbage)
    assert_load_error(path)


def test_corrupt_header_json(saved, no_unpickling):
    data = bytearray(saved.read_bytes())
    data[8] = ord("#")  # the header's opening brace
    saved.write_bytes(bytes(data))
    assert_load_error(saved)


def test_corrupt_metadata_json(saved, tmp_path, no_unpickling):
    tensors, _ = read_raw(saved)
    bad = write_raw(tmp_path / "bad.safetensors", tensors, '{"format": "rgl_agent.policy", ')
    assert_load_error(bad, "not valid JSON")


def test_plain_safetensors_file_without_metadata(tmp_path, no_unpickling):
    path = tmp_path / "other.safetensors"
    save_file({"w": torch.zeros(3)}, str(path))
    assert_load_error(path, "not an rgl_agent policy file")


# ---------------------------------------------------------------------- no code execution
class _Payload:
    """Unpickling this creates ``marker`` (harmless stand-in for arbitrary code)."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (open, (str(self.marker), "w"))


@pytest.mark.parametrize("writer", ["pickle", "torch.save", "torch.save-legacy"])
def test_pickle_payload_renamed_to_safetensors_is_rejected_not_executed(tmp_path, writer):
    marker = tmp_path / "code-ran"
    path = tmp_path / "policy.safetensors"
    obj = {"state_dict": {"w": torch.zeros(2)}, "payload": _Payload(marker)}
    if writer == "pickle":
        path.write_bytes(pickle.dumps(obj))
    else:
        torch.save(obj, path, _use_new_zipfile_serialization=writer == "torch.save")
    assert_load_error(path, "corrupt or truncated")
    assert not marker.exists(), "loading the file executed its pickle payload"


def test_training_checkpoint_is_read_weights_only(tmp_path):
    """Training checkpoints are torch.save files; load_checkpoint must refuse a pickled global."""
    from rgl_agent.training.checkpoint import load_checkpoint, save_checkpoint

    marker = tmp_path / "code-ran"
    path = tmp_path / "last.pt"
    torch.save({"state": {"stage": "rl"}, "payload": _Payload(marker)}, path)
    with pytest.raises(ValueError, match=r"last.pt: refused: .*objects other than tensors"):
        load_checkpoint(path)
    assert not marker.exists(), "load_checkpoint executed a pickle payload"
    save_checkpoint(path, {"state": {"stage": "rl", "rl_episodes": 3}, "w": torch.ones(2)})
    assert load_checkpoint(path)["state"]["rl_episodes"] == 3


# ---------------------------------------------------------------------- mismatches
def test_other_method_is_refused_by_a_subclass(tmp_path):
    path = tmp_path / "onestep.safetensors"
    make("mp-rgl-onestep").save(path)
    assert_load_error(path, "'mp-rgl-onestep'", "'mp-rgl-multistep'", loader=MPRGLMultistepPolicy.load)
    orca = tmp_path / "orca.safetensors"
    make("orca").save(orca)
    assert_load_error(orca, "'orca'", loader=MPRGLOnestepPolicy.load)
    assert isinstance(ORCAPolicy.load(orca), ORCAPolicy)


@pytest.mark.parametrize(
    "edit, words",
    [
        (lambda m: m.update(method="sarl"), ["unknown method 'sarl'"]),
        (lambda m: m.update(format="sb3.policy"), ["format", "'sb3.policy'"]),
        (lambda m: m.update(format_version=99), ["format_version 99"]),
        (lambda m: m.pop("format_version"), ["format_version None"]),
        (lambda m: m.pop("config"), ["lacks", "config"]),
        (lambda m: m.pop("observation_layout"), ["lacks", "observation_layout"]),
        (lambda m: m["observation_layout"].update(robot=["px", "py"]), ["observation layout mismatch", "'robot'"]),
        (lambda m: m["observation_layout"].update(humans=["px", "py", "vx", "vy"]),
         ["observation layout mismatch", "'humans'"]),
        (lambda m: m["observation_layout"].update(frame="robot-centric"),
         ["observation layout mismatch", "'frame'", "robot-centric"]),
        (lambda m: m["config"].update(human_radius=-1.0), ["invalid config", "human_radius"]),
        (lambda m: m["config"].update(humn_num=5), ["invalid config", "humn_num"]),
        (lambda m: m.update(config=[1, 2]), ["config"]),
        (lambda m: m["settings"].update(hidden=64), ["cannot rebuild", "hidden"]),
        (lambda m: m["settings"].update(depth=0), ["cannot rebuild", "depth"]),
        (lambda m: m["settings"].update(seed=-5), ["cannot rebuild", "seed"]),
    ],
    ids=["method", "format", "format_version", "no-format_version", "no-config", "no-layout", "layout-robot",
         "layout-humans", "layout-frame", "config-value", "config-key", "config-type", "settings-key", "settings-depth",
         "settings-seed"],
)
def test_mismatched_metadata(saved, tmp_path, edit, words, no_unpickling):
    bad = edited(saved, tmp_path / "bad.safetensors", edit)
    assert_load_error(bad, *words)


@pytest.mark.parametrize("change", ["missing", "unexpected", "shape"])
def test_mismatched_weights(saved, tmp_path, change, no_unpickling):
    tensors, meta = read_raw(saved)
    key = sorted(tensors)[0]
    if change == "missing":
        tensors.pop(key)
    elif change == "unexpected":
        tensors["extra.weight"] = torch.zeros(3)
    else:
        tensors[key] = torch.zeros(*tensors[key].shape, 2)
    bad = write_raw(tmp_path / "bad.safetensors", tensors, meta)
    err = assert_load_error(bad, "weights do not match", "'mp-rgl-onestep'")
    assert (key if change != "unexpected" else "extra.weight") in str(err)


def test_file_of_another_config_loads_with_that_config(tmp_path):
    """The config travels in the file: a unicycle policy comes back unicycle."""
    p = make("mp-rgl-multistep", kinematics="unicycle", human_num=7, time_step=0.5)
    p.save(tmp_path / "u.safetensors")
    q = load_policy(tmp_path / "u.safetensors")
    assert q.config == p.config and q.config.kinematics == "unicycle"
    assert q.observation_space["humans"].shape == (7, 5)


# ---------------------------------------------------------------------- atomic save
def test_crash_while_writing_keeps_the_previous_file(saved, monkeypatch):
    old = load_policy(saved)
    real_fsync = os.fsync

    def crashing_fsync(fd):  # the bytes are in the temporary file, then the disk fills up
        raise OSError("disk full (simulated)")

    monkeypatch.setattr(os, "fsync", crashing_fsync)
    with pytest.raises(OSError, match="simulated"):
        make(seed=99).save(saved)
    monkeypatch.undo()
    assert os.fsync is real_fsync
    assert same_weights(load_policy(saved), old), "a failed save damaged the previous file"
    assert sorted(p.name for p in saved.parent.iterdir()) == [saved.name], "a failed save left its temporary file"


def test_failing_rename_keeps_the_previous_file(saved, monkeypatch):
    old = load_policy(saved)

    def failing_replace(src, dst):
        raise OSError("rename failed (simulated)")

    monkeypatch.setattr(os, "replace", failing_replace)
    with pytest.raises(OSError, match="simulated"):
        make(seed=99).save(saved)
    monkeypatch.undo()
    assert same_weights(load_policy(saved), old)
    assert sorted(p.name for p in saved.parent.iterdir()) == [saved.name]


def test_save_fsyncs_before_the_rename(saved, monkeypatch):
    """Without an fsync the rename can reach the disk before the data (power loss: an empty file)."""
    events = []
    real_fsync, real_replace = os.fsync, os.replace
    monkeypatch.setattr(os, "fsync", lambda fd: (events.append("fsync"), real_fsync(fd))[1])
    monkeypatch.setattr(os, "replace", lambda a, b: (events.append("replace"), real_replace(a, b))[1])
    make(seed=5).save(saved)
    assert "fsync" in events and events.index("fsync") < events.index("replace"), events


def _kill_while_writing(script: str, pause: tuple[float, float], **popen) -> None:
    """Run ``script`` (which prints "ready", then rewrites a file forever) and SIGKILL it after
    a random pause of pause[0] + U * pause[1] seconds."""
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, **popen)
    try:
        assert proc.stdout.readline().strip() == b"ready"
        time.sleep(pause[0] + np.random.default_rng().random() * pause[1])
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
        proc.stdout.close()


def test_sigkill_during_repeated_saves_never_leaves_a_broken_file(tmp_path):
    """A subprocess saves two different policies in turn to one path; SIGKILL at some moment:
    the file then holds one of them, complete."""
    path = tmp_path / "policy.safetensors"
    script = textwrap.dedent(
        f"""
        import sys, rgl_agent
        from crowdnav_env.gym_env import CrowdNavEnv
        env = CrowdNavEnv()
        ps = [rgl_agent.make_policy("mp-rgl-multistep", env.observation_space, env.action_space, seed=s)
              for s in (1, 2)]
        ps[0].save({str(path)!r})
        print("ready", flush=True)
        i = 0
        while True:
            ps[i % 2].save({str(path)!r}); i += 1
        """
    )
    _kill_while_writing(script, pause=(0.3, 0.5), env={**os.environ, "OMP_NUM_THREADS": "1"})
    env = CrowdNavEnv()
    refs = [rgl_agent.make_policy("mp-rgl-multistep", env.observation_space, env.action_space, seed=s) for s in (1, 2)]
    got = load_policy(path)
    assert any(same_weights(got, r) for r in refs), "the file holds neither policy"


# ---------------------------------------------------------------------- damaged files
def test_corrupted_weight_bytes_fail_the_checksum(saved):
    """safetensors has no checksum of its own: the file carries the sha256 of its tensor bytes,
    and bytes flipped inside the tensor data are refused."""
    data = bytearray(saved.read_bytes())
    off = data_offset(saved)
    for i in range(off + 10, len(data), 997):
        data[i] ^= 0xFF
    saved.write_bytes(bytes(data))
    assert_load_error(saved)


def test_non_finite_weights_are_refused_naming_the_tensor(saved, tmp_path):
    tensors, meta = read_raw(saved)
    key = sorted(tensors)[0]
    tensors[key] = torch.full_like(tensors[key], float("nan"))
    assert_load_error(write_raw(tmp_path / "nan.safetensors", tensors, meta), key)


@pytest.mark.parametrize(
    "edit",
    [lambda m: m["observation_layout"].pop("slots"), lambda m: m["observation_layout"].update(slots="five"),
     lambda m: m.update(action_space={"type": "box"}), lambda m: m.update(action_space={"kind": "discrete"}),
     lambda m: m.update(observation_layout=["robot"])],
    ids=["no-slots", "slots-not-int", "box-without-bounds", "no-type", "layout-not-a-dict"],
)
def test_malformed_layout_metadata_is_a_policy_file_error(saved, tmp_path, edit):
    bad = edited(saved, tmp_path / "bad.safetensors", edit)
    assert_load_error(bad)


def test_a_file_of_another_package_version_warns_or_is_refused(saved, tmp_path):
    """The package version in the metadata is checked on load: a file of rgl_agent 99.0 gives a
    warning or a PolicyFileError naming the version."""
    bad = edited(saved, tmp_path / "v99.safetensors", lambda m: m.update(package_version="99.0.0"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            load_policy(bad)
        except PolicyFileError as e:
            assert "99.0.0" in str(e)
            return
    assert any("99.0.0" in str(w.message) for w in caught), "a file of another package version loaded silently"


@pytest.mark.parametrize("damage", ["truncated", "garbage"])
def test_a_corrupt_training_checkpoint_error_names_the_file(tmp_path, damage):
    from rgl_agent.training.checkpoint import load_checkpoint, save_checkpoint

    path = tmp_path / "last.pt"
    save_checkpoint(path, {"state": {"stage": "rl"}, "w": torch.ones(1000)})
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2] if damage == "truncated" else os.urandom(len(data)))
    with pytest.raises(Exception) as info:
        load_checkpoint(path)
    assert str(path) in str(info.value), f"the error does not name the file: {info.value!r}"


# ---------------------------------------------------------------------- benchmark tables
@pytest.mark.parametrize("fail_at", ["fsync", "replace"])
def test_benchmark_write_atomic_keeps_the_previous_table(tmp_path, monkeypatch, fail_at):
    """crowdnav_env.atomic.atomic_write (used for table.md, summary.json, ...): a crash before the
    rename leaves the previous table whole and no temporary file behind."""
    from crowdnav_env.atomic import atomic_write as write_atomic

    table = tmp_path / "table.md"
    write_atomic(table, "| old | table |\n")

    def crash(*args):
        raise OSError(f"{fail_at} failed (simulated)")

    monkeypatch.setattr(os, fail_at, crash)
    with pytest.raises(OSError, match="simulated"):
        write_atomic(table, "| new | table |\n" * 10_000)
    monkeypatch.undo()
    assert table.read_text() == "| old | table |\n"
    assert [p.name for p in tmp_path.iterdir()] == ["table.md"]


def test_benchmark_tables_survive_sigkill(tmp_path):
    """A subprocess rewrites a 1 MB table in a loop, alternating two contents; after SIGKILL the
    table is one of them, whole."""
    table = tmp_path / "table.md"
    a, b = "a" * 1_000_000 + "\n", "b" * 1_000_000 + "\n"
    script = textwrap.dedent(
        f"""
        from pathlib import Path
        from crowdnav_env.atomic import atomic_write as write_atomic
        p = Path({str(table)!r})
        a, b = "a" * 1_000_000 + "\\n", "b" * 1_000_000 + "\\n"
        write_atomic(p, a)
        print("ready", flush=True)
        i = 0
        while True:
            write_atomic(p, b if i % 2 else a); i += 1
        """
    )
    _kill_while_writing(script, pause=(0.2, 0.3), cwd=REPO)
    assert table.read_text() in (a, b), "a half-written table after SIGKILL"


# ---------------------------------------------------------------------- shipped checkpoints
def _shipped() -> list[Path]:
    from rgl_agent.pretrained import SB3_NAMES, parse_checkpoint_name, pretrained_dir

    # SB3 weights: tests/rgl_agent/sb3/test_sb3_pretrained.py
    return sorted(p for p in Path(pretrained_dir()).glob("*.safetensors")
                  if (parse_checkpoint_name(p.name) or ("",))[0] not in SB3_NAMES)


@pytest.mark.parametrize("path", _shipped(), ids=lambda p: p.name)
def test_shipped_checkpoints_pass_the_load_checks(path, no_unpickling):
    """Every checkpoint shipped in rgl_agent/pretrained loads through the validated path
    (metadata, layout, weights), without unpickling, with finite weights."""
    from rgl_agent.pretrained import parse_checkpoint_name

    policy = load_policy(path)
    assert parse_checkpoint_name(path.name) is not None, f"{path.name} is no <name>[-<variant>]-seed<k> file"
    assert policy.method == parse_checkpoint_name(path.name)[0]
    assert all(torch.isfinite(t).all() for t in policy.state_dict().values() if t.is_floating_point())
