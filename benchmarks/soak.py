"""Soak run: a million env steps and a long policy-driven evaluation, unattended.

Part 1: at least ``--steps`` env steps (default 1,000,000) of random actions, over several
settings in turn (single env: circle / square crossing, discrete / continuous, holonomic /
unicycle, centralised / decentralised ORCA, nonstop and randomised humans; PettingZoo env with
3 robots), episodes one after another on one env object per setting.
Part 2: ``--decisions`` decisions (default 5000) each of the ORCA policy and an untrained
MP-RGL-Multistep policy (d = 2, w = 2) driving the robot of ``CrowdCircle-v0``.

Checked on every step: finite observation and reward; every ``--check-space-every`` steps the
observation is inside ``observation_space``; every episode ends (terminated or truncated) by
``max_steps``. Resident memory (VmRSS of /proc/self/status) is sampled at the start, after one
warm-up episode of every setting, every 100k steps and at the end; the growth from the warm-up
sample to the end must stay under ``--max-growth-mb`` (default 50 MB).

Writes ``soak.md`` and ``soak.json`` under ``--out`` (default: ``benchmarks/results`` beside this
script; atomically); exits 1 when a check fails.

    nice -n 10 python benchmarks/soak.py                # the full run (a few minutes)
    python benchmarks/soak.py --steps 20000 --decisions 50 --out soak-quick   # a quick look
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from crowdnav_env import ConfigError
from crowdnav_env.atomic import atomic_write
from crowdnav_env.gym_env import CrowdNavEnv
from crowdnav_env.parallel_env import CrowdNavParallelEnv

#: (label, kind, settings, share of the random-action steps)
SETTINGS: list[tuple[str, str, dict[str, Any], float]] = [
    ("circle, 5 humans, discrete holonomic (benchmark)", "gym", {}, 0.30),
    ("circle, 10 humans, continuous unicycle", "gym",
     {"human_num": 10, "action_type": "continuous", "kinematics": "unicycle"}, 0.15),
    ("square, 8 humans, continuous holonomic, robot visible", "gym",
     {"scenario": "square_crossing", "human_num": 8, "action_type": "continuous", "robot_visible": True}, 0.15),
    ("circle, 6 nonstop randomised humans, decentralised ORCA, R = 6 m", "gym",
     {"human_num": 6, "nonstop_human": True, "randomize_attributes": True, "human_policy": "orca_decentralized",
      "circle_radius": 6.0}, 0.10),
    ("circle, 0 humans, dt = 0.1 s", "gym", {"human_num": 0, "time_step": 0.1}, 0.10),
    ("PettingZoo, 3 robots, 5 humans, discrete", "parallel", {"robot_num": 3, "human_num": 5}, 0.20),
]

#: Where soak.md / soak.json go unless ``--out`` says otherwise: this script's results folder.
RESULTS = Path(__file__).resolve().parent / "results"


def rss_mb() -> float:
    """Resident set size of this process in MB (VmRSS)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


class Tally:
    """Counts and the first few failures of each kind."""

    def __init__(self) -> None:
        self.steps = 0
        self.episodes = 0
        self.events: dict[str, int] = {}
        self.failures: dict[str, int] = {"non_finite_obs": 0, "non_finite_reward": 0, "obs_outside_space": 0,
                                         "unterminated_episode": 0, "aborted_episode": 0}
        self.examples: list[str] = []

    def fail(self, kind: str, what: str) -> None:
        self.failures[kind] += 1
        if len(self.examples) < 20:
            self.examples.append(f"{kind}: {what}")

    def event(self, e: str) -> None:
        self.events[e] = self.events.get(e, 0) + 1


def _obs_ok(obs: dict[str, np.ndarray]) -> bool:
    return bool(np.isfinite(obs["robot"]).all() and np.isfinite(obs["humans"]).all() and np.isfinite(obs["mask"]).all())


def gym_episode(env: CrowdNavEnv, seed: int, tally: Tally, label: str, check_every: int, act=None) -> int:
    """One episode of random actions (or ``act(obs)``); returns its steps."""
    obs, _ = env.reset(seed=seed)
    space, max_steps = env.observation_space, env.config.max_steps
    env.action_space.seed(seed)
    sample = env.action_space.sample
    for step in range(1, max_steps + 1):
        try:
            obs, reward, terminated, truncated, info = env.step(sample() if act is None else act(obs))
        except ConfigError as e:  # a nonstop human that cannot be re-spawned (see tests/test_fuzz_env_config.py)
            tally.fail("aborted_episode", f"{label} seed {seed} step {step}: {e}")
            tally.steps += step - 1
            return step - 1
        if not _obs_ok(obs):
            tally.fail("non_finite_obs", f"{label} seed {seed} step {step}")
        if not math.isfinite(reward):
            tally.fail("non_finite_reward", f"{label} seed {seed} step {step}: {reward}")
        if (tally.steps + step) % check_every == 0 and not space.contains(obs):
            tally.fail("obs_outside_space", f"{label} seed {seed} step {step}")
        if terminated or truncated:
            tally.episodes += 1
            tally.event(info["event"])
            tally.steps += step
            return step
    tally.fail("unterminated_episode", f"{label} seed {seed}: no end after max_steps={max_steps}")
    tally.steps += max_steps
    return max_steps


def parallel_episode(env: CrowdNavParallelEnv, seed: int, tally: Tally, label: str, check_every: int) -> int:
    """One PettingZoo episode of random actions; returns its steps (robot-steps are not counted twice)."""
    obs, _ = env.reset(seed=seed)
    max_steps = env.config.max_steps
    spaces = {a: env.action_space(a) for a in env.possible_agents}
    for i, s in enumerate(spaces.values()):
        s.seed(seed + i)
    for step in range(1, max_steps + 1):
        try:
            obs, rewards, terms, truncs, infos = env.step({a: spaces[a].sample() for a in env.agents})
        except ConfigError as e:
            tally.fail("aborted_episode", f"{label} seed {seed} step {step}: {e}")
            tally.steps += step - 1
            return step - 1
        for a, o in obs.items():
            if not _obs_ok(o):
                tally.fail("non_finite_obs", f"{label} seed {seed} step {step} {a}")
            if not math.isfinite(rewards[a]):
                tally.fail("non_finite_reward", f"{label} seed {seed} step {step} {a}")
            if (tally.steps + step) % check_every == 0 and not env.observation_space(a).contains(o):
                tally.fail("obs_outside_space", f"{label} seed {seed} step {step} {a}")
            if terms[a] or truncs[a]:
                tally.event(infos[a]["event"])
        if not env.agents:
            tally.episodes += 1
            tally.steps += step
            return step
    tally.fail("unterminated_episode", f"{label} seed {seed}: robots {env.agents} live after max_steps={max_steps}")
    tally.steps += max_steps
    return max_steps


def policy_eval(name: str, decisions: int, tally: Tally, check_every: int) -> dict[str, Any]:
    """Drive CrowdCircle-v0 with a policy for ``decisions`` decisions; returns its numbers."""
    import rgl_agent

    env_kwargs = {"action_type": "continuous"} if name == "orca" else {}
    env = CrowdNavEnv(**env_kwargs)
    policy = rgl_agent.make_policy(name, env.observation_space, env.action_space, config=env.config, seed=0)
    done = 0
    counts: dict[str, int] = {}
    bad_actions = 0
    episodes0, seed = tally.episodes, 10_000
    label = f"policy {name}"

    def act(obs):
        nonlocal done, bad_actions
        a, _ = policy.predict(obs, deterministic=True)
        done += 1
        if env.action_space.shape == (2,) and not np.all(np.isfinite(a)):
            bad_actions += 1
        return a

    t0 = time.perf_counter()
    before = dict(tally.events)
    while done < decisions:
        gym_episode(env, seed, tally, label, check_every, act=act)
        seed += 1
    wall = time.perf_counter() - t0
    for k, v in tally.events.items():
        if v - before.get(k, 0):
            counts[k] = v - before.get(k, 0)
    return {"policy": name, "decisions": done, "episodes": tally.episodes - episodes0, "events": counts,
            "non_finite_actions": bad_actions, "wall_s": round(wall, 2),
            "ms_per_decision": round(1000 * wall / max(done, 1), 3)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python benchmarks/soak.py", description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--steps", type=int, default=1_000_000, help="random-action env steps in all (default 1e6)")
    p.add_argument("--decisions", type=int, default=5000, help="decisions per policy in part 2 (default 5000)")
    p.add_argument("--max-growth-mb", type=float, default=50.0)
    p.add_argument("--check-space-every", type=int, default=97, help="observation_space.contains every this many steps")
    p.add_argument("--torch-threads", type=int, default=1,
                   help="torch intra-op threads (default 1: on a shared CPU 2 threads made one MP-RGL decision "
                        "60x slower)")
    p.add_argument("--out", type=Path, default=RESULTS, help="folder of soak.md and soak.json (default: %(default)s)")
    args = p.parse_args(argv)
    command = "python benchmarks/soak.py " + " ".join(shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv))

    t_start = time.perf_counter()
    cpu0 = time.process_time()
    rss_start = rss_mb()  # before torch / rgl_agent are imported
    import torch

    import rgl_agent  # noqa: F401  (imported before the warm-up sample: ~200 MB of libraries, not growth)
    from rgl_agent.evaluation.provenance import machine  # here, not at the top: rss_start is before torch

    torch.set_num_threads(args.torch_threads)
    rss_imported = rss_mb()
    tally = Tally()
    envs = []
    for label, kind, kwargs, share in SETTINGS:
        env = CrowdNavParallelEnv(**kwargs) if kind == "parallel" else CrowdNavEnv(**kwargs)
        envs.append((label, kind, env, share))
    # warm-up: one episode of each setting, so lazily built objects are in the baseline
    for i, (label, kind, env, _) in enumerate(envs):
        (parallel_episode if kind == "parallel" else gym_episode)(env, i, tally, label, args.check_space_every)
    warm = Tally()  # one decision of each policy, so their lazily built parts are in the baseline too
    for name in ("orca", "mp-rgl-multistep"):
        policy_eval(name, 1, warm, args.check_space_every)
    gc.collect()
    rss_warm = rss_mb()
    samples = [{"steps": tally.steps, "rss_mb": round(rss_warm, 1), "t_s": round(time.perf_counter() - t_start, 1)}]
    per_setting = []
    next_sample = 100_000
    seed = 1000
    for label, kind, env, share in envs:
        target = tally.steps + int(share * args.steps) + 1
        s0, e0, t0 = tally.steps, tally.episodes, time.perf_counter()
        run = parallel_episode if kind == "parallel" else gym_episode
        while tally.steps < target:
            run(env, seed, tally, label, args.check_space_every)
            seed += 1
            if tally.steps >= next_sample:
                samples.append({"steps": tally.steps, "rss_mb": round(rss_mb(), 1),
                                "t_s": round(time.perf_counter() - t_start, 1)})
                next_sample += 100_000
        wall = time.perf_counter() - t0
        per_setting.append({"setting": label, "kind": kind, "settings": kwargs_of(env), "steps": tally.steps - s0,
                            "episodes": tally.episodes - e0, "wall_s": round(wall, 2),
                            "steps_per_s": round((tally.steps - s0) / wall, 1)})
        print(f"{label}: {tally.steps - s0} steps, {tally.episodes - e0} episodes, "
              f"{(tally.steps - s0) / wall:.0f} steps/s, "
              f"RSS {rss_mb():.1f} MB", flush=True)
    random_steps = tally.steps
    policies = [policy_eval(name, args.decisions, tally, args.check_space_every)
                for name in ("orca", "mp-rgl-multistep")]
    for r in policies:
        print(f"policy {r['policy']}: {r['decisions']} decisions, {r['episodes']} episodes, "
              f"{r['ms_per_decision']} ms/decision", flush=True)
    gc.collect()
    rss_end = rss_mb()
    samples.append({"steps": tally.steps, "rss_mb": round(rss_end, 1), "t_s": round(time.perf_counter() - t_start, 1)})
    duration = time.perf_counter() - t_start
    growth = rss_end - rss_warm
    checks = {
        "steps >= target": random_steps >= args.steps,
        "no non-finite observation": tally.failures["non_finite_obs"] == 0,
        "no non-finite reward": tally.failures["non_finite_reward"] == 0,
        "observations inside observation_space": tally.failures["obs_outside_space"] == 0,
        "every episode ended by max_steps": tally.failures["unterminated_episode"] == 0,
        "no episode aborted by an exception": tally.failures["aborted_episode"] == 0,
        "no non-finite policy action": all(r["non_finite_actions"] == 0 for r in policies),
        f"RSS growth < {args.max_growth_mb:g} MB": growth < args.max_growth_mb,
    }
    try:
        load = os.getloadavg()
    except OSError:
        load = (float("nan"),) * 3
    result = {
        "command": command, "git": _script_rev(), "machine": machine(),
        "load_average_at_end": [round(x, 2) for x in load], "torch_threads": args.torch_threads,
        "niceness": os.nice(0),
        "date": time.strftime("%Y-%m-%d", time.gmtime(time.time() - duration)),
        "duration_s": round(duration, 1), "cpu_s": round(time.process_time() - cpu0, 1),
        "random_action_steps": random_steps, "total_env_steps": tally.steps, "episodes": tally.episodes,
        "events": tally.events, "failures": tally.failures, "failure_examples": tally.examples,
        "memory_mb": {"start": round(rss_start, 1), "after_imports": round(rss_imported, 1),
                      "after_warmup": round(rss_warm, 1), "end": round(rss_end, 1),
                      "growth_after_warmup": round(growth, 1), "max_growth_allowed": args.max_growth_mb,
                      "samples": samples},
        "settings": per_setting, "policies": policies, "checks": checks, "passed": all(checks.values()),
    }
    atomic_write(args.out / "soak.json", json.dumps(result, indent=2) + "\n")
    atomic_write(args.out / "soak.md", markdown(result))
    print(f"{'PASSED' if result['passed'] else 'FAILED'}: {tally.steps} steps in {duration:.0f} s, "
          f"RSS {rss_start:.1f} -> {rss_warm:.1f} (warm) -> {rss_end:.1f} MB; written to {args.out}/soak.md",
          flush=True)
    return 0 if result["passed"] else 1


def _script_rev() -> str:
    """The commit of the checkout this script is in (not of the current folder)."""
    from rgl_agent.evaluation.provenance import git_rev

    return git_rev(RESULTS.parent)


def kwargs_of(env) -> dict[str, Any]:
    """The settings that differ from the defaults."""
    from crowdnav_env import CrowdNavConfig

    default = CrowdNavConfig(robot_num=env.config.robot_num).to_dict()
    return {k: v for k, v in env.config.to_dict().items() if default[k] != v}


def markdown(r: dict[str, Any]) -> str:
    m, mem = r["machine"], r["memory_mb"]
    lines = [
        "# Soak run",
        "",
        f"Command: `{r['command']}` (niceness {r['niceness']}), git `{r['git']}`, {r['date']}.",
        f"Machine: {m['cpu']}, `nproc` = {m['nproc']}, Python {m['python']}; shared with other work "
        f"(load average at the end {', '.join(str(x) for x in r['load_average_at_end'])}), so speeds are lower bounds.",
        "",
        f"**{'PASSED' if r['passed'] else 'FAILED'}**: {r['total_env_steps']:,} env steps "
        f"({r['random_action_steps']:,} with random actions), {r['episodes']:,} episodes in {r['duration_s']:.0f} s "
        f"wall ({r['cpu_s']:.0f} s CPU).",
        "",
        "| check | result |",
        "|---|---|",
    ]
    lines += [f"| {k} | {'yes' if v else '**NO**'} |" for k, v in r["checks"].items()]
    lines += [
        "",
        "## Memory (VmRSS)",
        "",
        f"Start {mem['start']} MB, after importing torch and rgl_agent {mem['after_imports']} MB, after one warm-up "
        f"episode per setting and one decision per policy {mem['after_warmup']} MB, end {mem['end']} MB: "
        f"growth {mem['growth_after_warmup']:+.1f} MB after warm-up (allowed < {mem['max_growth_allowed']:g} MB).",
        "",
        "| env steps | RSS MB | time s |",
        "|---:|---:|---:|",
    ]
    lines += [f"| {s['steps']:,} | {s['rss_mb']} | {s['t_s']} |" for s in mem["samples"]]
    lines += ["", "## Random actions, per setting", "", "| setting | steps | episodes | steps/s |",
              "|---|---:|---:|---:|"]
    lines += [f"| {s['setting']} | {s['steps']:,} | {s['episodes']:,} | {s['steps_per_s']:,.0f} |"
              for s in r["settings"]]
    lines += ["", "## Policy-driven evaluation (CrowdCircle-v0)", "",
              "| policy | decisions | episodes | outcomes | ms/decision |", "|---|---:|---:|---|---:|"]
    lines += [f"| {p['policy']} | {p['decisions']:,} | {p['episodes']} | "
              f"{', '.join(f'{k} {v}' for k, v in sorted(p['events'].items()))} | {p['ms_per_decision']} |"
              for p in r["policies"]]
    lines += ["", "MP-RGL-Multistep is untrained (random weights): the point is stability, not success.", "",
              "## Episode outcomes (all parts)", "", ", ".join(f"{k}: {v:,}" for k, v in sorted(r["events"].items())),
              ""]
    fails = {k: v for k, v in r["failures"].items() if v}
    lines += ["## Failures", "", (", ".join(f"{k}: {v}" for k, v in fails.items()) if fails else "none"), ""]
    lines += [f"- {e}" for e in r["failure_examples"]]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit(main())
