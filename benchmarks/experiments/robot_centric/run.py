"""Robot-centric MP-RGL (``mp-rgl-rc``) against the world-frame MP-RGL-Multistep on a short schedule,
tested on the benchmark scene and on scenes the policies were not trained on.

    python benchmarks/experiments/robot_centric/run.py train mp-rgl-rc [--minutes 18]
    python benchmarks/experiments/robot_centric/run.py train mp-rgl-multistep [--minutes 18]
    python benchmarks/experiments/robot_centric/run.py evaluate [--episodes 100] [--workers 2]

(with this checkout's packages importable: installed from it, or ``PYTHONPATH=.`` in its root).

``train``: one seed of the short schedule below (300 IL episodes, 1000 RL episodes, 20 updates per
RL episode; epsilon decay, target updates and validation scaled down with it) in
``runs/robot_centric/<method>-seed<k>`` (git-ignored; resumable: re-run the same command), stopping
early after ``--minutes`` of wall time (the run stays resumable; the best-validation checkpoint so
far is what ``evaluate`` uses). Its config, validation log and timing are copied here.
``evaluate``: each method's best checkpoint, greedy, on the first ``--episodes`` test seeds of
CrowdCircle-v0 (5 humans, as trained), CrowdCircle-v0 with 10 humans, and CrowdSquare-v0 (square
crossing); writes ``results.json`` and ``results.md`` here. Short schedule, one seed: a smoke-level
comparison, not the paper's protocol.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[2]
RUNS = ROOT / "runs" / "robot_centric"
METHODS = ("mp-rgl-rc", "mp-rgl-multistep")
SCENES = {
    "circle (5 humans, as trained)": {},
    "circle, 10 humans": {"human_num": 10},
    "square crossing (CrowdSquare-v0)": {"scenario": "square_crossing"},
}
SHORT_SCHEDULE = dict(il_episodes=300, il_epochs=50, rl_episodes=1000, train_batches=20, epsilon_decay_episodes=400,
                      target_update_interval=100, val_interval=250, val_episodes=100, checkpoint_interval=50)


def run_dir(method: str, seed: int) -> Path:
    return RUNS / f"{method}-seed{seed}"


def train(method: str, seed: int, minutes: float) -> None:
    from crowdnav_env.atomic import atomic_write
    from rgl_agent.training import TrainConfig, Trainer

    cfg = TrainConfig(method=method, seed=seed, **SHORT_SCHEDULE)
    out = run_dir(method, seed)
    t0 = time.time()
    trainer = Trainer(cfg, out, progress=False).learn(stop_after_s=60.0 * minutes)
    info = {"method": method, "seed": seed, "wall_s": time.time() - t0, "stopped_early": trainer.stopped_early,
            "rl_episodes_done": trainer.state["rl_episodes"], "best_val_avg_return": trainer.state["best_val"],
            "best_episode": trainer.state["best_episode"]}
    keep = HERE / f"{method}-seed{seed}"
    keep.mkdir(exist_ok=True)
    for name in ("config.json", "val.csv", "il.csv", "timing.json"):
        atomic_write(keep / name, (out / name).read_bytes())
    atomic_write(keep / "train.json", (json.dumps(info, indent=2) + "\n").encode())
    print(json.dumps(info), flush=True)


def evaluate_all(seed: int, episodes: int, workers: int) -> None:
    from crowdnav_env import benchmark_seeds
    from crowdnav_env.atomic import atomic_write
    from rgl_agent.evaluation import PolicySpec, evaluate
    from rgl_agent.evaluation.provenance import git_rev, machine_line
    from rgl_agent.evaluation.table import LABELS

    seeds = benchmark_seeds("test")[:episodes]
    results: dict[str, dict[str, dict[str, float]]] = {}
    for method in METHODS:
        ckpt = run_dir(method, seed) / "best.safetensors"
        results[method] = {}
        for scene, env in SCENES.items():
            t0 = time.time()
            r = evaluate(PolicySpec(method, checkpoint=str(ckpt), train_seed=seed), seeds, env, workers=workers)
            results[method][scene] = {**r.summary, "wall_s": time.time() - t0}
            print(method, scene, json.dumps(results[method][scene]), flush=True)
    trained = {m: json.loads((HERE / f"{m}-seed{seed}" / "train.json").read_text()) for m in METHODS}
    record = {"seeds": f"benchmark_seeds('test')[:{episodes}]", "train_seed": seed, "schedule": SHORT_SCHEDULE,
              "trained": trained, "results": results, "git": git_rev(HERE), "machine": machine_line()}
    atomic_write(HERE / "results.json", (json.dumps(record, indent=2) + "\n").encode())
    keys = ("success", "collision", "timeout", "extra_time", "avg_return")
    lines = [f"# Robot-centric MP-RGL vs world-frame MP-RGL-Multistep (short schedule, train seed {seed})", "",
             f"Greedy, {episodes} test seeds per scene; best-validation checkpoints of one short run each "
             f"(schedule: {json.dumps(SHORT_SCHEDULE)}). Commit {record['git']}, {record['machine']}.", "",
             "| method | scene | " + " | ".join(keys) + " |", "|" + "---|" * (len(keys) + 2)]
    for method in METHODS:
        for scene in SCENES:
            s = results[method][scene]
            cells = " | ".join(f"{s[k]:.3f}" for k in keys)
            lines.append(f"| {LABELS.get(method, method)} | {scene} | {cells} |")
    lines += ["", "Training (wall s, RL episodes done, best validation avg return at RL episode):"]
    for m, t in trained.items():
        lines.append(f"- {m}: {t['wall_s']:.0f} s, {t['rl_episodes_done']} RL episodes"
                     f"{' (stopped early)' if t['stopped_early'] else ''}, best {t['best_val_avg_return']:.3f} "
                     f"at {t['best_episode']}")
    atomic_write(HERE / "results.md", ("\n".join(lines) + "\n").encode())
    print("\n".join(lines))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("train")
    t.add_argument("method", choices=METHODS)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--minutes", type=float, default=18.0, help="wall-clock budget (then it stops, resumable)")
    e = sub.add_parser("evaluate")
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--episodes", type=int, default=100)
    e.add_argument("--workers", type=int, default=2, help="evaluation processes")
    a = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    if a.cmd == "train":
        train(a.method, a.seed, a.minutes)
    else:
        evaluate_all(a.seed, a.episodes, a.workers)


if __name__ == "__main__":
    main()
