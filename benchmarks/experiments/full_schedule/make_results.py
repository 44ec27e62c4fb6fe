"""Build benchmarks/results/training_results.md from the shipped metadata and the test JSONs.

    python benchmarks/results/training_scripts/make_results.py

Runs are grouped by schedule (``schedule_run.paper_schedule`` in ``rgl_agent/pretrained/*.json``):
means are taken only over seeds trained with the same schedule. The reduced-schedule MP-RGL-Multistep
seed-0 run of the first session, superseded in the package by the full-schedule run, is kept under
``benchmarks/results/reduced_schedule/``.
"""
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, ".")
from rgl_agent.training.report import PAPER_TABLE1, table

R = Path("benchmarks/results")
P = Path("rgl_agent/pretrained")
OLD = R / "reduced_schedule"
METHODS = ["lm-sarl-linear", "rgl-linear", "mp-rgl-onestep", "mp-rgl-multistep"]
KEYS = ("success", "collision", "timeout", "extra_time", "avg_return", "max_diff", "discomfort_per_s")


def runs() -> list[dict]:
    """One dict per trained checkpoint with a test result: method, seed, full (bool), meta, test."""
    out = []
    metas = [(p, P) for p in P.glob("*-seed*.json")] + [(p, OLD) for p in OLD.glob("pretrained_meta_*.json")]
    for mp, where in metas:
        meta = json.loads(mp.read_text())
        m, seed = meta["method"], meta["seed"]
        test = (R if where == P else OLD) / f"training_test_{m}-seed{seed}.json"
        full = meta["schedule_run"]["paper_schedule"] == "paper schedule"
        if where == P and not full and (OLD / f"pretrained_meta_{m}-seed{seed}.json").is_file():
            continue  # superseded: the same name now ships the full-schedule run
        if not test.is_file():
            continue
        out.append({"method": m, "seed": seed, "full": full, "meta": meta, "test": json.loads(test.read_text()),
                    "shipped": where == P})
    return sorted(out, key=lambda r: (METHODS.index(r["method"]), not r["full"], r["seed"]))


def fmt(k: str, v: float) -> str:
    return f"{v:.2f}" if k == "extra_time" else f"{v:.3f}"


def rows(rs: list[dict], full: bool) -> str:
    lines = []
    for m in METHODS:
        group = [r for r in rs if r["method"] == m and r["full"] == full]
        if not group:
            continue
        ps = PAPER_TABLE1[m]
        lines.append(f"| {m} | paper (5 seeds) | {ps[0]} | {ps[1]} | | {ps[2]} | {ps[3]} | {ps[4]} | |")
        for r in group:
            lines.append(f"| {m} | measured, seed {r['seed']} | " + " | ".join(fmt(k, r["test"][k]) for k in KEYS) + " |")
        if len(group) > 1:
            cells = []
            for k in KEYS:
                v = np.array([r["test"][k] for r in group])
                cells.append(f"{fmt(k, v.mean())} +- {fmt(k, v.std())}")
            lines.append(f"| {m} | measured, mean +- std of {len(group)} seeds | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def schedule_rows(rs: list[dict]) -> str:
    head = ("| run | schedule | IL demos (kept) | IL updates | RL episodes done (planned) | RL updates | best val. at RL episode | "
            "wall time IL / RL (min) | RL episodes/s | ms/update IL / RL | collection | shipped |\n|---|---|---|---|---|---|---|---|---|---|---|---|")
    lines = [head]
    for r in rs:
        meta = r["meta"]
        s, t, cfg = meta["schedule_run"], meta["timing"], meta["train_config"]
        bv = meta["best_val"] or {}
        il_min = (t["il_collect_s"] + t["il_train_s"]) / 60
        rl_min = (t["rl_collect_s"] + t["rl_update_s"] + t["val_s"]) / 60
        coll = "worker process" if cfg.get("async_collection", False) else "in-process"
        lines.append(
            f"| {r['method']} seed {r['seed']} | {'paper' if r['full'] else 'reduced'} | {s['il_episodes']} ({s.get('il_kept', '?')}) | "
            f"{s['il_updates']} | {s['rl_episodes_done']} ({s['rl_episodes_planned']}) | {s['rl_updates']} | {bv.get('rl_episode', '?')} | "
            f"{il_min:.1f} / {rl_min:.1f} | {t['rl_episodes_per_s']:.2f} | {t['il_ms_per_update']:.1f} / {t['rl_ms_per_update']:.1f} | "
            f"{coll} | {'yes' if r['shipped'] else 'no (superseded)'} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    rs = runs()
    head = (R / "training_scripts" / "results_head.md").read_text()
    tail = (R / "training_scripts" / "results_tail.md").read_text()
    orca = table([R / "training_test_orca_margin0.json", R / "training_test_orca_margin0.2.json"])
    hdr = "| method | source | Success | Collision | Timeout | Extra Time (s) | Avg. Return | Max Diff. | discomfort /s |\n|---|---|---|---|---|---|---|---|---|\n"
    text = (head + "\n## Test set, paper's schedule (500 test seeds, best-validation checkpoint, greedy)\n\n"
            + hdr + rows(rs, True)
            + "\n## Test set, reduced schedule (first session; see below for what was reduced)\n\n"
            + orca + rows(rs, False)
            + "\n## Schedules actually run\n\n" + schedule_rows(rs) + "\n" + tail)
    (R / "training_results.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
