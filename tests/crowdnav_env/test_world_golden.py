"""Every registered world, made through gym.make, replays the golden episodes recorded before the
single env's step and reset path was tuned for speed, bit for bit (tests/data/make_world_golden.py)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import crowdnav_env

DATA = Path(__file__).resolve().parents[1] / "data"


def _golden_module():
    spec = importlib.util.spec_from_file_location("make_world_golden", DATA / "make_world_golden.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


golden = _golden_module()
CASES = golden.cases()


@pytest.fixture(scope="module")
def stored():
    with np.load(golden.OUT) as f:
        yield {k: f[k] for k in f.files}


def test_every_registered_id_has_golden_episodes_with_both_action_types(stored):
    recorded = {key.split("/")[0] for key in stored}
    assert recorded == set(crowdnav_env.ENV_IDS)
    for env_id in crowdnav_env.ENV_IDS:
        for kind in ("discrete", "continuous"):
            assert f"{env_id}/{kind}/{golden.SEEDS[0]}/rows" in stored, f"{env_id} {kind}"


@pytest.mark.parametrize("name", sorted(CASES))
def test_gym_make_episodes_equal_the_golden_file_bit_for_bit(name, stored):
    env_id, kwargs, kind = CASES[name]
    env = gym.make(env_id, **kwargs)
    for seed in golden.SEEDS:
        record = golden.episode(env, kind, seed)
        prefix = f"{name}/{seed}/"
        assert sorted(record) == sorted(k[len(prefix):] for k in stored if k.startswith(prefix)), name
        for part, value in record.items():
            expected = stored[prefix + part]
            assert value.dtype == expected.dtype, f"{name} seed {seed} {part}"
            np.testing.assert_array_equal(value, expected, err_msg=f"{name} seed {seed} {part}")
    env.close()
