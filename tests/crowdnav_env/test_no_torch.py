"""The env is usable without torch: importing and stepping it never imports torch."""

from __future__ import annotations

import subprocess
import sys


def test_importing_and_stepping_the_env_does_not_import_torch():
    code = ("import sys, gymnasium as gym, crowdnav_env\n"
            "env = gym.make('CrowdCircle-v0'); env.reset(seed=0); env.step(0)\n"
            "crowdnav_env.parallel_env(robot_num=2).reset(seed=0)\n"
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('torch', 'rgl_agent', 'stable_baselines3'))\n"
            "assert not bad, bad\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
