"""Several robots crossing one ORCA crowd, each driven by its own ORCA policy (PettingZoo API).

    python examples/multi_robot.py [--robots 3] [--humans 5] [--episodes 3] [--seed 0] [--margin 0.2]

Each robot decides from its own observation only (itself, then the humans and the other robots,
masked when gone): it runs ORCA towards its goal, assuming everyone it sees keeps their velocity.
The humans do not see the robots (the benchmark's setting), so a margin of 0 m collides often
(the paper's ORCA row); the default 0.2 m is the RGL test script's.
"""

from __future__ import annotations

import argparse
from collections import Counter

import numpy as np
import pyrvo

import crowdnav_env


class ORCARobot:
    """ORCA towards the goal from one observation (REFERENCE section 6, ``safety_margin`` in m)."""

    def __init__(self, time_step: float, safety_margin: float = 0.0) -> None:
        self.time_step = time_step
        self.safety_margin = safety_margin

    def velocity(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """World-frame velocity (vx, vy) in m/s for one robot's observation."""
        px, py, vx, vy, radius, gx, gy, v_pref, _ = obs["robot"].astype(np.float64)
        others = obs["humans"][obs["mask"] > 0].astype(np.float64)
        sim = pyrvo.RVOSimulator(self.time_step, 10.0, 10, 5.0, 5.0, radius + 0.01 + self.safety_margin, v_pref)
        sim.add_agent((px, py), 10.0, 10, 5.0, 5.0, radius + 0.01 + self.safety_margin, v_pref)
        sim.set_agent_velocity(0, (vx, vy))
        for ox, oy, ovx, ovy, orad in others.tolist():
            j = sim.add_agent((ox, oy), 10.0, 10, 5.0, 5.0, orad + 0.01 + self.safety_margin, v_pref)
            sim.set_agent_velocity(j, (ovx, ovy))
            sim.set_agent_pref_velocity(j, (ovx, ovy))
        to_goal = np.array([gx - px, gy - py])
        dist = float(np.hypot(*to_goal))
        pref = to_goal / dist * v_pref if dist > 1.0 else to_goal * v_pref
        sim.set_agent_pref_velocity(0, tuple(pref.tolist()))
        sim.do_step()
        return np.array(sim.get_agent_velocity(0).to_tuple())


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, default=3)
    parser.add_argument("--humans", type=int, default=5)
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--margin", type=float, default=0.2, help="ORCA safety margin in m")
    args = parser.parse_args(argv)

    # Continuous holonomic actions: a normalised command, velocity = command * v_pref.
    env = crowdnav_env.parallel_env(robot_num=args.robots, human_num=args.humans, action_type="continuous")
    v_pref = env.config.robot_v_pref
    policies = {agent: ORCARobot(env.config.time_step, args.margin) for agent in env.possible_agents}
    outcomes: Counter[str] = Counter()
    for episode in range(args.episodes):
        obs, _ = env.reset(seed=args.seed + episode)
        returns = dict.fromkeys(env.possible_agents, 0.0)
        ended = {}
        while env.agents:
            actions = {
                a: np.clip(policies[a].velocity(obs[a]) / v_pref, -1.0, 1.0).astype(np.float32) for a in env.agents
            }
            obs, rewards, terms, truncs, infos = env.step(actions)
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
