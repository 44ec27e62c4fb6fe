"""The obstacle-free envs replay the golden episodes recorded before scenarios and obstacles existed."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).resolve().parents[1] / "data"


def _golden_module():
    spec = importlib.util.spec_from_file_location("make_env_golden", DATA / "make_env_golden.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


golden = _golden_module()


@pytest.mark.parametrize("env_id", sorted(golden.GOLDEN_IDS))
def test_full_episodes_equal_the_golden_file_bit_for_bit(env_id):
    from crowdnav_env.gym_env import CrowdNavEnv

    stored = np.load(DATA / "env_golden_episodes.npz")
    env = CrowdNavEnv(**golden.GOLDEN_IDS[env_id])
    for seed in golden.GOLDEN_SEEDS:
        record = golden.episode(env, seed)
        for key, value in record.items():
            np.testing.assert_array_equal(
                value, stored[f"{env_id}/{seed}/{key}"], err_msg=f"{env_id} seed {seed} {key}"
            )


def test_digests_of_hundreds_of_seeds_and_variants_are_unchanged():
    stored = json.loads((DATA / "env_golden_digests.json").read_text())
    now = golden.digests()
    for name, seeds in stored.items():
        changed = [s for s, d in seeds.items() if now[name][s] != d and not d.startswith("ConfigError")]
        assert not changed, f"{name}: episodes changed for seeds {changed[:10]}"
