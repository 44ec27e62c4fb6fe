"""Regenerate the golden episodes of every registered world (run from the repository root).

Writes ``world_golden_episodes.npz`` beside this script: for a few seeds of every id that
``import crowdnav_env`` registers (``crowdnav_env.ENV_IDS``), made through ``gym.make`` with its
default wrappers, the whole record of one episode under seeded discrete actions (NumPy integers,
what ``Discrete.sample`` returns) and under seeded continuous commands, plus visible-human and
unicycle variants: the stacked observations (every key, obstacle keys included), per step the
reward, flags, distances, clock and reward terms, the events, and the final simulator state.
The action sequences are those of ``make_env_speed_golden.py``.

The file was generated from the code before the single env's step and reset path was tuned for
speed (commit 1bea152); every later version must reproduce it bit for bit.

    python tests/data/make_world_golden.py
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np

import crowdnav_env
from crowdnav_env.atomic import atomic_open

HERE = Path(__file__).resolve().parent
OUT = HERE / "world_golden_episodes.npz"
SEEDS = (0, 7)


def _speed_golden():
    spec = importlib.util.spec_from_file_location("make_env_speed_golden", HERE / "make_env_speed_golden.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def cases() -> dict[str, tuple[str, dict, str]]:
    """name -> (registered id, extra gym.make settings, action kind): every registered id with
    discrete and continuous actions, then the visible-human and unicycle variants."""
    out: dict[str, tuple[str, dict, str]] = {}
    for env_id in crowdnav_env.ENV_IDS:
        out[f"{env_id}/discrete"] = (env_id, {}, "numpy_int")
        out[f"{env_id}/continuous"] = (env_id, {"action_type": "continuous"}, "continuous")
    out["CrowdCircle-v0/visible_unicycle"] = (
        "CrowdCircle-v0", {"action_type": "continuous", "robot_visible": True, "kinematics": "unicycle"}, "continuous"
    )
    out["CrowdSquare-v0/visible"] = ("CrowdSquare-v0", {"robot_visible": True, "human_num": 10}, "numpy_int")
    out["CrowdCorridor-v0/unicycle"] = ("CrowdCorridor-v0", {"kinematics": "unicycle"}, "numpy_int")
    out["CrowdDoorway-v0/visible"] = ("CrowdDoorway-v0", {"action_type": "continuous", "robot_visible": True},
                                      "continuous")
    out["CrowdObstacles-v0/visible_unicycle"] = (
        "CrowdObstacles-v0", {"action_type": "continuous", "robot_visible": True, "kinematics": "unicycle"},
        "continuous",
    )
    return out


def episode(env: gym.Env, kind: str, seed: int) -> dict[str, np.ndarray]:
    """One episode's record: ``obs_<key>`` stacked (T + 1 rows), ``rows`` (T, 11): reward,
    terminated, truncated, min_dist, time, step, the three reward terms, min_dist_agents and
    min_dist_obstacles (-1 where absent), ``event`` (T,), and the final ``humans`` / ``robots``
    full states (n, 9)."""
    sim = env.unwrapped.sim
    obs, _ = env.reset(seed=seed)
    stacked = {k: [v] for k, v in obs.items()}
    rows, events = [], []
    for a in _speed_golden().actions(kind, seed, sim.config.max_steps + 1):
        obs, r, term, trunc, info = env.step(a)
        for k, v in obs.items():
            stacked[k].append(v)
        t = info["reward_terms"]
        rows.append([r, term, trunc, info["min_dist"], info["time"], info["step"], t["success"], t["collision"],
                     t["discomfort"], info.get("min_dist_agents", -1.0), info.get("min_dist_obstacles", -1.0)])
        events.append(info["event"])
        if term or trunc:
            break
    out = {f"obs_{k}": np.stack(v) for k, v in stacked.items()}
    out["rows"] = np.array(rows, dtype=np.float64)
    out["event"] = np.array(events)
    out["humans"], out["robots"] = sim.humans.full_state(), sim.robots.full_state()
    return out


def records() -> dict[str, np.ndarray]:
    """``<case>/<seed>/<part>`` -> array, for every case and seed."""
    arrays: dict[str, np.ndarray] = {}
    for name, (env_id, kwargs, kind) in cases().items():
        env = gym.make(env_id, **kwargs)
        for seed in SEEDS:
            for part, value in episode(env, kind, seed).items():
                arrays[f"{name}/{seed}/{part}"] = value
        env.close()
    return arrays


def main() -> int:
    arrays = records()
    with atomic_open(OUT, "wb") as f:
        np.savez_compressed(f, **arrays)
    print(f"wrote {len(arrays)} arrays to {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
