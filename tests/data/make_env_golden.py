"""Regenerate the golden episodes of the obstacle-free envs (run from the repository root).

Writes two files beside this script:

- ``env_golden_episodes.npz``: for a few seeds of ``CrowdCircle-v0`` and ``CrowdSquare-v0``, the full
  observation, reward, termination and info sequences of one episode under a fixed discrete
  action sequence (action ``(7 * t + 3) % 81`` at step t).
- ``env_golden_digests.json``: a SHA-256 digest of the same record for 300 seeds of both ids and of a
  few variant settings (attribute randomisation, nonstop humans, unicycle, 20 humans, the
  PettingZoo env with 3 robots), so that a change of spawn or step code is caught on many seeds.

The files were first generated from the code as it was before scenarios, obstacles and the legacy
settings were added; every later version must reproduce them bit for bit.

    python tests/data/make_env_golden.py
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np

import crowdnav_env  # noqa: F401  (registers the ids)
from crowdnav_env.atomic import atomic_open, atomic_write
from crowdnav_env.config import ConfigError
from crowdnav_env.gym_env import CrowdNavEnv
from crowdnav_env.parallel_env import CrowdNavParallelEnv

HERE = Path(__file__).resolve().parent
GOLDEN_IDS = {"CrowdCircle-v0": {"scenario": "circle_crossing"}, "CrowdSquare-v0": {"scenario": "square_crossing"}}
GOLDEN_SEEDS = (0, 1, 2, 1000)
DIGEST_SEEDS = range(300)
VARIANTS = {
    "circle_randomized": {"scenario": "circle_crossing", "randomize_attributes": True},
    "circle_nonstop": {"scenario": "circle_crossing", "nonstop_human": True},
    "circle_unicycle": {"scenario": "circle_crossing", "kinematics": "unicycle"},
    "circle_20": {"scenario": "circle_crossing", "human_num": 20},
    "square_10_visible": {"scenario": "square_crossing", "human_num": 10, "robot_visible": True},
}
VARIANT_SEEDS = range(60)
PARALLEL_SEEDS = range(30)


def action_at(t: int) -> int:
    """The fixed discrete action of step t (every heading and speed, deterministic)."""
    return (7 * t + 3) % 81


def episode(env: CrowdNavEnv, seed: int) -> dict[str, np.ndarray]:
    """One episode's record: stacked observations (T + 1 rows) and per-step values (T rows)."""
    obs, _ = env.reset(seed=seed)
    rows = {k: [v] for k, v in obs.items()}
    rewards, flags, min_dist, times, terms, events = [], [], [], [], [], []
    t = 0
    while True:
        obs, r, term, trunc, info = env.step(action_at(t))
        t += 1
        for k, v in obs.items():
            rows[k].append(v)
        rewards.append(r)
        flags.append((term, trunc))
        min_dist.append(info["min_dist"])
        times.append(info["time"])
        terms.append([info["reward_terms"][k] for k in ("success", "collision", "discomfort")])
        events.append(info["event"])
        if term or trunc:
            break
    out = {f"obs_{k}": np.stack(v) for k, v in rows.items()}
    out.update(
        reward=np.array(rewards, dtype=np.float64),
        flags=np.array(flags, dtype=bool),
        min_dist=np.array(min_dist, dtype=np.float64),
        time=np.array(times, dtype=np.float64),
        reward_terms=np.array(terms, dtype=np.float64),
        event=np.array(events),
    )
    return out


def parallel_episode(env: CrowdNavParallelEnv, seed: int) -> dict[str, np.ndarray]:
    """The PettingZoo env's record: every agent's observations, rewards and infos, in order."""
    obs, _ = env.reset(seed=seed)
    parts: list[np.ndarray] = [v for a in sorted(obs) for v in obs[a].values()]
    t = 0
    while env.agents:
        actions = {a: action_at(t + 5 * i) for i, a in enumerate(env.agents)}
        obs, rew, term, trunc, info = env.step(actions)
        t += 1
        for a in sorted(obs):
            parts.extend(obs[a].values())
            parts.append(np.array([rew[a], term[a], trunc[a], info[a]["min_dist"], info[a]["time"]], dtype=np.float64))
            parts.append(np.array([info[a]["event"]]))
    return {f"part_{i}": p for i, p in enumerate(parts)}


def digest(record: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for key in sorted(record, key=lambda k: (len(k), k)):
        v = np.ascontiguousarray(record[key])
        h.update(key.encode())
        h.update(str(v.dtype).encode() + str(v.shape).encode())
        h.update(v.tobytes())
    return h.hexdigest()


def digests() -> dict[str, dict[str, str]]:
    """seed -> digest for every id and variant; a reset that raises records its error text."""
    out: dict[str, dict[str, str]] = {}
    plan = [(name, kw, DIGEST_SEEDS) for name, kw in GOLDEN_IDS.items()]
    plan += [(name, kw, VARIANT_SEEDS) for name, kw in VARIANTS.items()]
    for name, kwargs, seeds in plan:
        env = CrowdNavEnv(**kwargs)
        out[name] = {}
        for s in seeds:
            try:
                out[name][str(s)] = digest(episode(env, s))
            except ConfigError as error:
                out[name][str(s)] = f"ConfigError: {error}"
    penv = CrowdNavParallelEnv(robot_num=3)
    out["parallel_3"] = {str(s): digest(parallel_episode(penv, s)) for s in PARALLEL_SEEDS}
    return out


def golden_arrays() -> dict[str, np.ndarray]:
    arrays: dict[str, np.ndarray] = {}
    for env_id, kwargs in GOLDEN_IDS.items():
        env = CrowdNavEnv(**kwargs)
        for s in GOLDEN_SEEDS:
            for k, v in episode(env, s).items():
                arrays[f"{env_id}/{s}/{k}"] = v
    return arrays


def main() -> int:
    arrays = golden_arrays()
    with atomic_open(HERE / "env_golden_episodes.npz", "wb") as f:
        np.savez_compressed(f, **arrays)
    atomic_write(HERE / "env_golden_digests.json", json.dumps(digests(), indent=1, sort_keys=True) + "\n")
    print(f"wrote {len(arrays)} arrays and the digests to {HERE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
