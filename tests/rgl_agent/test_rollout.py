"""The ORCA demonstrator of imitation learning (rgl_agent.rollout.orca_chooser) for both robot kinematics."""

import math

import numpy as np
import pytest

from crowdnav_env.gym_env import CrowdNavEnv
from crowdnav_env.kinematics import UNICYCLE_MAX_TURN
from rgl_agent.policies import ORCAPolicy
from rgl_agent.rollout import orca_chooser, run_episodes


def _demonstrator(kinematics: str, human_num: int):
    envs = [CrowdNavEnv(action_type="continuous", kinematics=kinematics, human_num=human_num) for _ in range(2)]
    orca = ORCAPolicy(envs[0].observation_space, envs[0].action_space, config=envs[0].config, safety_margin=0.15)
    return envs, orca


@pytest.mark.parametrize("kinematics", ["holonomic", "unicycle"])
def test_orca_demonstrations_reach_the_goal_in_an_empty_world_for_either_kinematics(kinematics):
    # A unicycle robot used to get the holonomic command (velocity / v_pref read as speed and turn): it never arrived.
    envs, orca = _demonstrator(kinematics, human_num=0)
    episodes = run_episodes(envs, list(range(6)), orca_chooser(orca), keep_obs=False)
    assert [e.event for e in episodes] == ["success"] * 6


def test_orca_holonomic_command_is_the_velocity_over_v_pref():
    envs, orca = _demonstrator("holonomic", human_num=0)
    obs, _ = envs[0].reset(seed=3)
    batch = {k: v[None] for k, v in obs.items()}
    (command,) = orca_chooser(orca)(None, batch)
    v = orca.orca_velocity(obs["robot"].astype(np.float64), obs["humans"].astype(np.float64), obs["mask"])
    np.testing.assert_array_equal(command, np.clip(v / envs[0].config.robot_v_pref, -1, 1).astype(np.float32))


def test_orca_unicycle_command_is_speed_and_heading_change_of_the_orca_velocity():
    envs, orca = _demonstrator("unicycle", human_num=0)
    obs, _ = envs[0].reset(seed=3)
    robot = obs["robot"].astype(np.float64)
    v = orca.orca_velocity(robot, obs["humans"].astype(np.float64), obs["mask"])
    speed, turn = math.hypot(*v), math.atan2(v[1], v[0]) - robot[8]
    turn = (turn + math.pi) % (2 * math.pi) - math.pi
    expected = [2 * speed / envs[0].config.robot_v_pref - 1, np.clip(turn, -UNICYCLE_MAX_TURN, UNICYCLE_MAX_TURN)
                / UNICYCLE_MAX_TURN]
    (command,) = orca_chooser(orca)(None, {k: v[None] for k, v in obs.items()})
    np.testing.assert_allclose(command, np.clip(expected, -1, 1), atol=1e-6)


def test_orca_chooser_refuses_a_policy_on_a_discrete_action_space():
    env = CrowdNavEnv()
    with pytest.raises(ValueError, match="continuous"):
        orca_chooser(ORCAPolicy(env.observation_space, env.action_space, config=env.config))
