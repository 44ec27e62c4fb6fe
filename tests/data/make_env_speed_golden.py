"""Regenerate the digests that pin the env's step and reset path (run from the repository root).

Writes ``env_speed_digests.json`` beside this script: a SHA-256 digest of whole episodes under
seeded *continuous* actions (normalised commands drawn uniformly in [-1, 1]^2, so about a fifth
are longer than 1 and get scaled to v_pref, with every 17th command a hair outside the box, inside
its 1e-6 tolerance), under discrete actions given as NumPy integers (what ``Discrete.sample``
returns), for the obstacle-free ids, the legacy settings, unicycle robots, nonstop and visible
humans, the worlds with obstacles, float64 observations and the PettingZoo env. The golden
episodes of ``make_env_golden.py`` use discrete Python ints only; these cover the other action
paths. The file was generated from the code before the step path was rewritten for speed (commit
bfcbdf7); every later version must reproduce it bit for bit.

    python tests/data/make_env_speed_golden.py
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np

from crowdnav_env.atomic import atomic_write
from crowdnav_env.gym_env import CrowdNavEnv
from crowdnav_env.parallel_env import CrowdNavParallelEnv

HERE = Path(__file__).resolve().parent
#: name -> (CrowdNavEnv settings, action kind, seeds)
CASES = {
    "circle_continuous": ({"action_type": "continuous"}, "continuous", range(40)),
    "circle_numpy_int": ({}, "numpy_int", range(20)),
    "circle_10_continuous": ({"action_type": "continuous", "human_num": 10}, "continuous", range(15)),
    "circle_20_continuous": ({"action_type": "continuous", "human_num": 20}, "continuous", range(10)),
    "square_continuous": ({"action_type": "continuous", "scenario": "square_crossing"}, "continuous", range(15)),
    "unicycle_continuous": ({"action_type": "continuous", "kinematics": "unicycle"}, "continuous", range(15)),
    "randomized_continuous": ({"action_type": "continuous", "randomize_attributes": True}, "continuous", range(15)),
    "nonstop_continuous": ({"action_type": "continuous", "nonstop_human": True, "time_limit": 60.0}, "continuous",
                           range(8)),
    "visible_continuous": ({"action_type": "continuous", "robot_visible": True}, "continuous", range(15)),
    "decentralized_continuous": ({"action_type": "continuous", "human_policy": "orca_decentralized"}, "continuous",
                                 range(8)),
    "legacy_continuous": ({"action_type": "continuous", "legacy": True}, "continuous", range(15)),
    "legacy_numpy_int": ({"legacy": True}, "numpy_int", range(15)),
    "no_humans_continuous": ({"action_type": "continuous", "human_num": 0}, "continuous", range(3)),
    "corridor_continuous": ({"action_type": "continuous", "scenario": "corridor", "circle_radius": 5.0}, "continuous",
                            range(10)),
    "doorway_numpy_int": ({"scenario": "doorway"}, "numpy_int", range(10)),
    "obstacles_continuous": ({"action_type": "continuous", "scenario": "obstacle_field"}, "continuous", range(10)),
}
PARALLEL_CASES = {
    "parallel_3_continuous": ({"robot_num": 3, "action_type": "continuous"}, range(10)),
    "parallel_2_visible": ({"robot_num": 2, "robot_visible": True, "action_type": "continuous"}, range(10)),
}


def actions(kind: str, seed: int, count: int) -> list:
    """The seeded action sequence of one episode (at most ``count`` steps)."""
    rng = np.random.default_rng(10_000 + seed)
    if kind == "numpy_int":
        return [np.int64(a) for a in rng.integers(0, 81, count)]
    out = rng.uniform(-1.0, 1.0, (count, 2)).astype(np.float32)
    out[::17] = np.sign(out[::17]) * np.float32(1.0 + 5e-7)  # outside the box, inside the tolerance
    return list(out)


def episode(env: CrowdNavEnv, kind: str, seed: int) -> dict[str, np.ndarray]:
    obs, _ = env.reset(seed=seed)
    parts = {f"o0_{k}": v for k, v in obs.items()}
    rows = []
    for t, a in enumerate(actions(kind, seed, env.config.max_steps + 1)):
        obs, r, term, trunc, info = env.step(a)
        for k, v in obs.items():
            parts[f"o{t + 1}_{k}"] = v
        terms = info["reward_terms"]
        rows.append([r, term, trunc, info["min_dist"], info["time"], info["step"], terms["success"], terms["collision"],
                     terms["discomfort"], info.get("min_dist_agents", -1.0), info.get("min_dist_obstacles", -1.0)])
        parts[f"e{t}"] = np.array([info["event"]])
        if term or trunc:
            break
    parts["rows"] = np.array(rows, dtype=np.float64)
    state = env.sim.humans.full_state(), env.sim.robots.full_state()
    parts["final_humans"], parts["final_robots"] = state
    return parts


def parallel_episode(env: CrowdNavParallelEnv, seed: int) -> dict[str, np.ndarray]:
    obs, _ = env.reset(seed=seed)
    parts: dict[str, np.ndarray] = {}
    seq = actions("continuous", seed, (env.config.max_steps + 1) * env.config.robot_num)
    t = 0
    while env.agents:
        acts = {a: seq[t * env.config.robot_num + i] for i, a in enumerate(env.agents)}
        obs, rew, term, trunc, info = env.step(acts)
        for a in sorted(obs):
            for k, v in obs[a].items():
                parts[f"{t}_{a}_{k}"] = v
            parts[f"{t}_{a}_r"] = np.array([rew[a], term[a], trunc[a], info[a]["min_dist"], info[a]["time"]])
            parts[f"{t}_{a}_e"] = np.array([info[a]["event"]])
        parts[f"{t}_state"] = env.state()
        t += 1
    return parts


def digest(record: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for key in sorted(record):
        v = np.ascontiguousarray(record[key])
        h.update(key.encode())
        h.update(str(v.dtype).encode() + str(v.shape).encode())
        h.update(v.tobytes())
    return h.hexdigest()


def digests(names: list[str] | None = None) -> dict[str, dict[str, str]]:
    """name -> seed -> digest, for every case (or the named ones)."""
    out: dict[str, dict[str, str]] = {}
    for name, (kwargs, kind, seeds) in CASES.items():
        if names is None or name in names:
            env = CrowdNavEnv(**kwargs)
            out[name] = {str(s): digest(episode(env, kind, s)) for s in seeds}
    for name, (kwargs, seeds) in PARALLEL_CASES.items():
        if names is None or name in names:
            penv = CrowdNavParallelEnv(**kwargs)
            out[name] = {str(s): digest(parallel_episode(penv, s)) for s in seeds}
    return out


def main() -> int:
    atomic_write(HERE / "env_speed_digests.json", json.dumps(digests(), indent=1, sort_keys=True) + "\n")
    print(f"wrote {HERE / 'env_speed_digests.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
