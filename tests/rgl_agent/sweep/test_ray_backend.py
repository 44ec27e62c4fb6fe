"""init_ray's preloaded workers: bad preload lists fail before Ray starts, and the workers of a
local instance started with TRAINING_PRELOAD hold the trainer and torch._dynamo before their first
task (those of a default instance do not). That trials on preloaded workers train the same
policies as by hand is test_sweep.py's (its Ray instance is started with the preload)."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest
from conftest import REPO

pytest.importorskip("ray", reason='the sweep tests need Ray: pip install "crowdnav-rgl[distributed]"')

from rgl_agent.sweep.ray_backend import TRAINING_PRELOAD, init_ray, training_preload  # noqa: E402


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"address": "auto", "preload_modules": TRAINING_PRELOAD}, "preload_modules applies to a local Ray instance only"),
    ({"preload_modules": ["rgl_agent.training.trainre"]}, "preload module 'rgl_agent.training.trainre' cannot be"),
    ({"preload_modules": ["torch", 3]}, "preload module 3 cannot be imported"),
    ({"preload_modules": "torch"}, "preload_modules must be a sequence of module names, got the string 'torch'"),
])
def test_a_bad_preload_raises_one_error_naming_it_before_ray_starts(kwargs, message, monkeypatch):
    import ray

    def no_init(*a, **k):
        raise AssertionError("ray.init was called for a bad preload")

    monkeypatch.setattr(ray, "init", no_init)
    with pytest.raises(ValueError, match="^" + re.escape(message)):
        init_ray(**kwargs)


@pytest.mark.parametrize(("trials", "cpus", "cpus_per_trial", "preloaded"), [
    (8, 2, 1.0, True), (2, 2, 1.0, True), (1, 2, 1.0, False), (8, 2, 2.0, False), (4, 2, 0.5, True),
    (0, 2, 1.0, False)])
def test_workers_are_preloaded_only_when_every_worker_ray_starts_will_train_a_trial(trials, cpus, cpus_per_trial,
                                                                                    preloaded):
    assert training_preload(trials, cpus, cpus_per_trial) == (TRAINING_PRELOAD if preloaded else ())


def test_without_num_cpus_the_preload_rule_counts_every_core(monkeypatch):
    monkeypatch.setattr("os.cpu_count", lambda: 6)
    assert training_preload(5, None, 1.0) == () and training_preload(6, None, 1.0) == TRAINING_PRELOAD


_PROBE = """
import sys
import ray
from rgl_agent.sweep.ray_backend import TRAINING_PRELOAD, init_ray

@ray.remote(num_cpus=1)
def first_task_sees():
    return sorted(m for m in TRAINING_PRELOAD if m in sys.modules)

for preload in (TRAINING_PRELOAD, ()):
    assert init_ray(num_cpus=2, preload_modules=preload)
    print(sorted(map(tuple, ray.get([first_task_sees.remote() for _ in range(2)]))))
    ray.shutdown()
"""


def test_workers_of_a_preloaded_local_instance_hold_the_trainer_before_their_first_task():
    r = subprocess.run([sys.executable, "-c", _PROBE], cwd=REPO, capture_output=True, text=True, timeout=300,
                       check=False)
    assert r.returncode == 0, r.stderr[-2000:]
    preloaded, default = r.stdout.strip().splitlines()[-2:]
    assert preloaded == str([tuple(sorted(TRAINING_PRELOAD))] * 2)
    # a default worker imports only what unpickling the task needs (not the trainer, not dynamo)
    assert "rgl_agent.training.trainer" not in default and "torch._dynamo" not in default, default
