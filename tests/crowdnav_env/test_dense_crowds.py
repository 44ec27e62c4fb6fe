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


def test_crowds_that_cannot_be_placed_on_every_reset_are_refused_at_construction():
    import pytest

    from crowdnav_env import ConfigError

    CrowdNavEnv(human_num=21)  # 2.1 restarts per reset on average: accepted
    for n in (22, 25, 30):  # 6.4, > 100, never: refused, with the bound in the message
        with pytest.raises(ConfigError, match=rf"human_num={n} .*too dense .*at most 24 in 8 trials"):
            CrowdNavEnv(human_num=n)
    with pytest.raises(ConfigError, match=r"human_num=20 .*too dense"):
        CrowdNavEnv(human_num=20, randomize_attributes=True)
