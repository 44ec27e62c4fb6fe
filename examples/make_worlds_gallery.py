"""Make the GIFs of the worlds with static obstacles in docs/gallery/worlds/.

One short episode per world (``CrowdCorridor-v0``, ``CrowdDoorway-v0``, ``CrowdObstacles-v0``)
with the ORCA robot of ``rgl_agent`` (safety margin 0.2 m, continuous actions). The robot's ORCA
does not know the obstacles, so the script shows, for each world, the first of seeds 0..29 whose
episode ends in success (the first seed when none does); the chosen seeds are printed.

Run from the repository root: ``python examples/make_worlds_gallery.py`` (about a
minute on a CPU).
"""

from __future__ import annotations

import argparse
import io
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np

import crowdnav_env  # noqa: F401  (registers the ids)
import rgl_agent
from crowdnav_env.atomic import atomic_write
from crowdnav_env.render import SceneRenderer

ROOT = Path(__file__).resolve().parents[1]
WORLDS = ("CrowdCorridor-v0", "CrowdDoorway-v0", "CrowdObstacles-v0")
CROWD_KEYS = ("robot", "humans", "mask")  # rgl_agent's policies read the crowd, not the obstacle keys


def episode(env, policy, seed: int, renderer: SceneRenderer | None):
    """(final event, frames) of one episode; frames only when a renderer is given."""
    obs, _ = env.reset(seed=seed)
    frames = [renderer.draw(env.sim)] if renderer else []
    while True:
        action, _ = policy.predict({k: obs[k][None] for k in CROWD_KEYS}, deterministic=True)
        obs, _, term, trunc, info = env.step(np.asarray(action[0], dtype=np.float32))
        if renderer:
            frames.append(renderer.draw(env.sim))
        if term or trunc:
            return info["event"], frames


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=ROOT / "docs" / "gallery" / "worlds")
    p.add_argument("--size", type=int, default=360, help="frame width and height in pixels")
    a = p.parse_args(argv)
    from PIL import Image

    for env_id in WORLDS:
        env = gym.make(env_id, action_type="continuous").unwrapped
        crowd_space = gym.spaces.Dict({k: env.observation_space[k] for k in CROWD_KEYS})
        policy = rgl_agent.make_policy("orca", crowd_space, env.action_space, config=env.config, safety_margin=0.2)
        seed = next((s for s in range(30) if episode(env, policy, s, None)[0] == "success"), 0)
        event, frames = episode(env, policy, seed, SceneRenderer(env.config, size=a.size))
        images = [Image.fromarray(f).convert("P", palette=Image.ADAPTIVE, colors=64) for f in frames]
        buf = io.BytesIO()
        images[0].save(buf, format="GIF", save_all=True, append_images=images[1:],
                       duration=int(1000 * env.config.time_step), loop=0, optimize=True)
        path = a.out / f"{env_id.split('-')[0].lower()}.gif"
        atomic_write(path, buf.getvalue())
        print(f"{env_id}: seed {seed}, {event} after {len(frames) - 1} steps -> {path.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
