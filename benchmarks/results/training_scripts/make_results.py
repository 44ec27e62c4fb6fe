"""Build benchmarks/results/training_results.md from the shipped metadata and test JSONs."""
import json
import sys
from pathlib import Path

sys.path.insert(0, ".")
from rgl_agent.training.report import table  # noqa: E402

R = Path("benchmarks/results")
P = Path("rgl_agent/pretrained")
methods = ["lm-sarl-linear", "rgl-linear", "mp-rgl-onestep", "mp-rgl-multistep"]
res = [R / "training_test_orca_margin0.json", R / "training_test_orca_margin0.2.json"]
from rgl_agent.training.report import PAPER_TABLE1  # noqa: E402


def learned_rows() -> str:
    lines = []
    keys = ("success", "collision", "timeout", "extra_time", "avg_return", "max_diff", "discomfort_per_s")
    for m in methods:
        files = sorted(R.glob(f"training_test_{m}-seed*.json"))
        if not files:
            continue
        ps = PAPER_TABLE1[m]
        lines.append(f"| {m} | paper (5 seeds) | {ps[0]} | {ps[1]} | | {ps[2]} | {ps[3]} | {ps[4]} | |")
        rs = []
        for f in files:
            r = json.loads(f.read_text())
            rs.append(r)
            seed = f.stem.rsplit("seed", 1)[1]
            lines.append(f"| {m} | measured, seed {seed} | " + " | ".join(
                f"{r[k]:.3f}" if k != "extra_time" else f"{r[k]:.2f}" for k in keys) + " |")
        if len(rs) > 1:
            import numpy as np
            cells = []
            for k in keys:
                v = np.array([r[k] for r in rs])
                cells.append(f"{v.mean():.3f} +- {v.std():.3f}" if k != "extra_time" else f"{v.mean():.2f} +- {v.std():.2f}")
            lines.append(f"| {m} | measured, mean +- std of {len(rs)} seeds | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


out = []
w = out.append
w("# Training results (issue 5): REDUCED schedule, one training seed (two for RGL-Linear)\n")
w("**Read this first.** The numbers below come from a *reduced* schedule, not the paper's: one training seed "
  "(seed 0) per method (RGL-Linear also seed 1, with a 12-minute RL budget), the paper's imitation-learning phase (2000 ORCA demonstrations, 50 epochs) but at most "
  "3000 planned RL episodes, cut further by a wall-clock budget of about 54 minutes per method on a shared 2-vCPU "
  "machine (two runs at a time, other users' jobs running beside them). The paper uses 10000 RL episodes and "
  "five seeds. RGL-Linear completed its 3000; the others were stopped earlier (table below). "
  "The exploration schedule and the target-network interval were scaled down with it (below). "
  "They are *not* the paper's protocol; a later session must run the full schedule and more seeds.\n")
w("## Test set: 500 test seeds (`benchmark_seeds(\"test\")`), best-validation checkpoint, greedy\n")
w("Paper rows: REFERENCE section 5 (mean +- std over five seeds). Measured rows: this repo, one seed. "
  "Extra Time = mean navigation time of successful episodes - 8 s; Avg. Return as REFERENCE section 5; "
  "Max Diff. = 0.6846 - Avg. Return. ORCA runs as a continuous controller (its command = velocity / v_pref).\n")
w(table(res) + learned_rows())
w("")
w("## Schedules actually run\n")
w("| method | IL demos (kept) | IL epochs / updates | RL episodes done (planned) | RL updates | best val. at RL episode | wall time IL / RL (min) | RL episodes/s | ms/update IL / RL | planning (d, w) |")
w("|---|---|---|---|---|---|---|---|---|---|")
for m in methods:
  for mp in sorted(P.glob(f"{m}-seed*.json")):
    seed = mp.stem.rsplit("seed", 1)[1]
    if not (R / f"training_test_{m}-seed{seed}.json").is_file():
        continue
    meta = json.loads(mp.read_text())
    s, t = meta["schedule_run"], meta["timing"]
    bv = meta["best_val"] or {}
    test = meta.get("test", {})
    pl = test.get("planning", {})
    il_min = (t["il_collect_s"] + t["il_train_s"]) / 60
    rl_min = (t["rl_collect_s"] + t["rl_update_s"] + t["val_s"]) / 60
    w(f"| {m} seed {seed} | {s['il_episodes']} ({s.get('il_kept', '?')}) | {s['il_epochs']} / {s['il_updates']} | {s['rl_episodes_done']} ({s['rl_episodes_planned']}) | "
      f"{s['rl_updates']} | {bv.get('rl_episode', '?')} | {il_min:.1f} / {rl_min:.1f} | {t['rl_episodes_per_s']:.2f} | "
      f"{t['il_ms_per_update']:.1f} / {t['rl_ms_per_update']:.1f} | ({pl.get('depth')}, {pl.get('width')}) |")
w("")
w(open("runs/results_tail.md").read())
(R / "training_results.md").write_text("\n".join(out) + "\n")
print((R / "training_results.md").read_text())
