"""The ORCA robot (safety margin 0, continuous actions) on the originals' 500 test cases.

Runs every case of ``crowdnav_env.legacy_cases("test")`` through ``env.reset(options={"scenario":
case})``, once with the default settings and once with ``legacy=True`` (the originals'
deviations), and writes ``results.md`` beside this script. The originals' own code scores success
0.428 / collision 0.568 / navigation time 10.926 s / average return 0.0810 on these cases.

    python benchmarks/experiments/legacy_cases/check_orca.py   (from the repository root)
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

import crowdnav_env
import rgl_agent
from crowdnav_env.atomic import atomic_write
from crowdnav_env.gym_env import CrowdNavEnv
from crowdnav_env.metrics import EpisodeRecorder, summarize

HERE = Path(__file__).resolve().parent
TARGET = {"success": 0.428, "collision": 0.568, "nav_time": 10.926, "avg_return": 0.0810}


def run(legacy: bool) -> tuple[dict[str, float], list[str]]:
    env = CrowdNavEnv(action_type="continuous", legacy=legacy)
    policy = rgl_agent.make_policy("orca", env.observation_space, env.action_space, config=env.config,
                                   safety_margin=0.0)
    records, events = [], []
    for kw in crowdnav_env.legacy_resets("test", env.config):
        obs, _ = env.reset(**kw)
        rec = EpisodeRecorder(env.config, kw["seed"], obs["robot"][:2])
        while True:
            batch = {k: v[None] for k, v in obs.items()}
            action, _ = policy.predict(batch, deterministic=True)
            obs, r, term, trunc, info = env.step(np.asarray(action[0], dtype=np.float32))
            rec.add(r, info, env.sim.robots.position[0])
            if term or trunc:
                break
        records.append(rec.record())
        events.append(info["event"])
    return summarize(records, env.config), events


def main() -> int:
    rows, events = [], {}
    for legacy in (False, True):
        t0 = time.perf_counter()
        summary, events[legacy] = run(legacy)
        wall = time.perf_counter() - t0
        rows.append((legacy, summary, wall))
    same = sum(a == b for a, b in zip(events[False], events[True]))
    differ = [f"case {i}: {a} (defaults) vs {b} (legacy)"
              for i, (a, b) in enumerate(zip(events[False], events[True])) if a != b]
    lines = [
        "# ORCA robot on the originals' 500 test cases",
        "",
        "Made by `python benchmarks/experiments/legacy_cases/check_orca.py`: "
        "the ORCA robot at safety margin 0,",
        "continuous actions, on `crowdnav_env.legacy_cases(\"test\")`, "
        "run through `reset(options={\"scenario\": case})`.",
        "",
        "| settings | success | collision | timeout | nav time (s) | avg return | wall (s) |",
        "|---|---|---|---|---|---|---|",
        (f"| originals' code (target) | {TARGET['success']:.3f} | {TARGET['collision']:.3f} | 0.004 | "
        f"{TARGET['nav_time']:.3f} | {TARGET['avg_return']:.4f} | |"),
    ]
    for legacy, s, wall in rows:
        name = "legacy=True" if legacy else "defaults"
        lines.append(f"| {name} | {s['success']:.3f} | {s['collision']:.3f} | {s['timeout']:.3f} | "
                     f"{s['nav_time']:.3f} | {s['avg_return']:.5f} | {wall:.1f} |")
    lines += ["", (f"Episodes with the same final event under both settings: {same} of 500"
              f"{' (' + '; '.join(differ) + ')' if differ else ''}."),
              "The defaults differ from the originals on purpose (collision tested with the humans' real motion,",
              "30 s limit with collision and success before timeout, capped human speed, float32 observations);",
              "a changed outcome moves the success rate by 0.002 and the mean navigation time of the successes.", ""]
    for legacy, s, _ in rows:
        diffs = {k: abs(s[k] - v) for k, v in TARGET.items()}
        worst = max(diffs, key=diffs.get)
        lines.append(f"- {'legacy=True' if legacy else 'defaults'}: "
                     f"largest gap to the target {diffs[worst]:.4f} ({worst}); avg return {s['avg_return']!r}")
    text = "\n".join(lines) + "\n"
    atomic_write(HERE / "results.md", text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
