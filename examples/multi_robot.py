"""Several robots crossing one ORCA crowd, all driven by one single-robot policy (PettingZoo API).

    python examples/multi_robot.py [--policy orca|mp-rgl-multistep|...] [--robots 3] [--humans 5]
                                   [--episodes 3] [--seed 0] [--margin 0.2]

Each robot's observation has the single-robot layout (itself, then the humans and the other
robots, masked when gone), so one policy drives every robot: the live robots' observations are
stacked and decided in one batched ``predict``. ``orca`` runs the ORCA robot (a velocity
controller, continuous actions) with the given safety margin; a learned method loads its shipped
checkpoint (``rgl_agent.load_pretrained``) and acts on the 81 discrete actions. The humans do not
see the robots (the benchmark's setting).

Robot 0 starts at the benchmark's (0, -4); the others start elsewhere on the circle. RGL-Linear
and LM-SARL-Linear see the world from the robot (robot-centric features), so they drive every
robot (``--policy rgl-linear``: 9/9 successes on seeds 0-2). MP-RGL reads raw world-frame states
and was trained from (0, -4) only, so it brings robot 0 home but not the others (3/9).
"""

from __future__ import annotations

import argparse
from collections import Counter

import numpy as np

import crowdnav_env
import rgl_agent


def make(policy_name: str, robots: int, humans: int, margin: float):
    """(parallel env, policy) for one policy name."""
    if policy_name == "orca":
        env = crowdnav_env.parallel_env(robot_num=robots, human_num=humans, action_type="continuous")
        agent = env.possible_agents[0]
        policy = rgl_agent.make_policy(
            "orca", env.observation_space(agent), env.action_space(agent), config=env.config, safety_margin=margin
        )
    else:
        env = crowdnav_env.parallel_env(robot_num=robots, human_num=humans)
        policy = rgl_agent.load_pretrained(policy_name, observation_space=env.observation_space(env.possible_agents[0]))
    return env, policy


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default="orca", choices=rgl_agent.POLICY_NAMES)
    parser.add_argument("--robots", type=int, default=3)
    parser.add_argument("--humans", type=int, default=5)
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--margin", type=float, default=0.2, help="ORCA safety margin in m")
    args = parser.parse_args(argv)

    env, policy = make(args.policy, args.robots, args.humans, args.margin)
    outcomes: Counter[str] = Counter()
    for episode in range(args.episodes):
        obs, _ = env.reset(seed=args.seed + episode)
        returns = dict.fromkeys(env.possible_agents, 0.0)
        ended = {}
        while env.agents:
            live = list(env.agents)
            batch = {k: np.stack([obs[a][k] for a in live]) for k in obs[live[0]]}
            actions, _ = policy.predict(batch, deterministic=True)
            obs, rewards, terms, truncs, infos = env.step(dict(zip(live, actions)))
            for a, r in rewards.items():
                returns[a] += r
                if terms[a] or truncs[a]:
                    ended[a] = f"{infos[a]['event']} at {infos[a]['time']:.2f} s"
                    outcomes[infos[a]["event"]] += 1
        summary = ", ".join(f"{a}: {ended[a]} (return {returns[a]:+.3f})" for a in env.possible_agents)
        print(f"episode {episode} (seed {args.seed + episode}): {summary}")
    total = sum(outcomes.values())
    print("robot outcomes:", {k: f"{v}/{total}" for k, v in sorted(outcomes.items())})
    env.close()


if __name__ == "__main__":
    main()
