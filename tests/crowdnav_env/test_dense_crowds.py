"""Dense crowds: a config that is accepted places its crowd on every reset."""

from __future__ import annotations

from crowdnav_env.gym_env import CrowdNavEnv


def test_twenty_humans_place_on_the_seed_that_used_to_fail():
    # seed 2420 jammed at human 14 with one pass of sequential placement; a restart places it
    env = CrowdNavEnv(human_num=20)
    obs, _ = env.reset(seed=2420)
    assert obs["mask"].sum() == 20


def test_twenty_humans_reset_on_every_seed_of_a_range():
    env = CrowdNavEnv(human_num=20)
    for seed in range(2400, 2600):
        env.reset(seed=seed)
