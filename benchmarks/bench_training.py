"""Speed of the training loop: ms per update (batch 100) and episodes per second per phase.

    python benchmarks/bench_training.py [--updates 200] [--repeats 3] [--methods ...] [--value-frame] [--out DIR]

Writes ``training_speed.json`` into ``--out`` (default: ``benchmarks/results`` beside this script).

Per method, interleaved in one process (one torch thread), so that the ratios survive a noisy
shared machine: ``baseline`` (the first working version: per-minibatch gathering, V through the
planner's shared-human path, per-parameter Adam loop, two separate graphs for MP-RGL) against
``current`` (all minibatches of an episode gathered at once, plain graph for single states,
fused Adam, MP-RGL's two graphs stacked into one pass and RGL-Linear's graph, both with
hand-written gradients); for those two also ``fused_autograd`` (the same forward differentiated
by autograd, the previous version for MP-RGL). Also: ORCA demonstration episodes/s,
RL collection episodes/s with 1 and 4 envs (the planner batched across envs), and the
projection of the paper's schedule (2000 IL + 10000 RL episodes x 100 updates) from them.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import time
from pathlib import Path

import numpy as np
import torch

from crowdnav_env.atomic import atomic_write
from rgl_agent.rollout import make_envs, orca_chooser, planner_chooser, run_episodes
from rgl_agent.training.config import METHODS, TrainConfig
from rgl_agent.training.memory import td_targets
from rgl_agent.training.trainer import Trainer

__all__ = ["main"]

#: Where the result goes unless ``--out`` says otherwise: this script's results folder.
RESULTS = Path(__file__).resolve().parent / "results"


def _baseline_update(tr: Trainer, opt: torch.optim.Optimizer, g: torch.Generator, n: int) -> None:
    m = tr.memory
    for _ in range(n):
        idx = torch.randint(0, len(m), (100,), generator=g)
        robot, humans, mask = m.robot[idx], m.humans[idx], m.mask[idx]
        target = td_targets(m.reward[idx], m.next_value[idx], m.done[idx], tr.gamma)
        v = tr.value_net(robot[:, None], humans, mask)[:, 0]
        loss = torch.nn.functional.mse_loss(v, target)
        if tr.motion_net is not None:
            pred = tr.motion_net(robot, humans, mask)[0]
            w = mask[..., None]
            loss = loss + (((pred - m.next_humans[idx]) ** 2) * w).sum() / (w.sum() * 5)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()


def _fused_autograd_update(tr: Trainer, g: torch.Generator, n: int) -> None:
    """The previous MP-RGL path: the stacked (fused) forward, then ``loss.backward()`` (autograd)."""
    m = tr.memory
    idx = torch.randint(0, len(m), (n, 100), generator=g)
    target = td_targets(m.reward[idx], m.next_value[idx], m.done[idx], tr.gamma)
    for u in range(n):
        i = idx[u]
        mask = m.mask[i]
        v, pred = tr.fused(m.robot[i], m.humans[i], mask)
        loss = torch.nn.functional.mse_loss(v, target[u])
        if pred is not None:
            w = mask[..., None]
            loss = loss + (((pred - m.next_humans[i]) ** 2) * w).sum() / (w.sum() * 5).clamp(min=1.0)
        tr.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        tr.optimizer.step()


def _current_update(tr: Trainer, g: torch.Generator, n: int) -> None:
    m = tr.memory
    idx = torch.randint(0, len(m), (n, 100), generator=g)
    tr._train_on(idx, lambda i: td_targets(m.reward[i], m.next_value[i], m.done[i], tr.gamma))


def bench_method(method: str, updates: int, repeats: int) -> dict:
    cfg = TrainConfig(method=method, il_episodes=40, il_epochs=0, rl_episodes=0, val_episodes=0, num_envs=8)
    cur = Trainer(cfg, None, progress=False).learn()
    base = Trainer(cfg.replace(fused_update=False), None, progress=False).learn()
    base_params = list(base.value_net.parameters()) + (list(base.motion_net.parameters()) if base.motion_net else [])
    base_opt = torch.optim.Adam(base_params, lr=1e-3, foreach=False)
    g = torch.Generator().manual_seed(0)
    _baseline_update(base, base_opt, g, 10)
    _current_update(cur, g, 10)
    tb, tc, ta = [], [], []
    for _ in range(repeats):
        t = time.perf_counter()
        _baseline_update(base, base_opt, g, updates)
        tb.append(1000 * (time.perf_counter() - t) / updates)
        if cur.fused is not None:
            t = time.perf_counter()
            _fused_autograd_update(cur, g, updates)
            ta.append(1000 * (time.perf_counter() - t) / updates)
        t = time.perf_counter()
        _current_update(cur, g, updates)
        tc.append(1000 * (time.perf_counter() - t) / updates)
    acting = {}
    for n_envs in (1, 4):
        envs = make_envs(cfg.env, n_envs)
        rng = np.random.default_rng(0)
        seeds = list(range(50_000, 50_000 + 8))
        t = time.perf_counter()
        with torch.no_grad():
            eps = run_episodes(envs, seeds, planner_chooser(cur.policy, 0.3, rng), keep_obs=True)
        dt = time.perf_counter() - t
        acting[f"envs_{n_envs}"] = {"episodes_per_s": len(eps) / dt,
                                    "ms_per_env_step": 1000 * dt / sum(e.steps for e in eps)}
    autograd = {"ms_per_update_fused_autograd": float(np.median(ta))} if ta else {}
    return {"ms_per_update_baseline": float(np.median(tb)), **autograd, "ms_per_update_current": float(np.median(tc)),
            "speedup": float(np.median(tb) / np.median(tc)), "acting_epsilon_0.3": acting,
            "planning": {"depth": cur.policy.planner.depth, "width": cur.policy.planner.width}}


def bench_value_frame(updates: int, repeats: int) -> dict:
    """ms per update of MP-RGL-Multistep with the robot-centric f_V (the ``value_frame``
    ablation), eager (``fused_update=False``, the path of its first run) against fused, with the
    paper's world-frame MP-RGL (fused) as the reference; interleaved in one process."""
    cfg = TrainConfig(method="mp-rgl-multistep", il_episodes=40, il_epochs=0, rl_episodes=0, val_episodes=0, num_envs=8)
    rc = cfg.replace(value_frame="robot-centric")
    trainers = {"robot_centric_eager": Trainer(rc.replace(fused_update=False), None, progress=False).learn(),
                "robot_centric_fused": Trainer(rc, None, progress=False).learn(),
                "world_fused": Trainer(cfg, None, progress=False).learn()}
    g = torch.Generator().manual_seed(0)
    times: dict[str, list[float]] = {k: [] for k in trainers}
    for tr in trainers.values():
        _current_update(tr, g, 10)
    for _ in range(repeats):
        for k, tr in trainers.items():
            t = time.perf_counter()
            _current_update(tr, g, updates)
            times[k].append(1000 * (time.perf_counter() - t) / updates)
    med = {k: float(np.median(v)) for k, v in times.items()}
    return {**{f"ms_per_update_{k}": v for k, v in med.items()},
            "speedup_fused_over_eager": med["robot_centric_eager"] / med["robot_centric_fused"],
            "robot_centric_fused_over_world_fused": med["robot_centric_fused"] / med["world_fused"]}


def bench_denormals(checkpoint: Path, updates: int, repeats: int) -> dict:
    """ms per MP-RGL update from a run's ``last.pt`` (weights, Adam state, replay memory) with and
    without flushing denormals to zero; the optimiser state is reloaded before every measurement
    (a flushed step rewrites the denormal moments as zeros). Also counts the denormal entries."""
    from rgl_agent.training.checkpoint import load_checkpoint
    from rgl_agent.training.trainer import flush_denormals

    ck = load_checkpoint(checkpoint)
    cfg = TrainConfig.from_dict(json.loads((checkpoint.parent / "config.json").read_text()))
    tr = Trainer(cfg.replace(il_episodes=0, rl_episodes=0, val_episodes=0, num_envs=1), None, progress=False)
    tr.policy.load_state_dict(ck["policy"])
    tr.memory.load_state_dict(ck["memory"])
    moments = [v for st in ck["optimizer"]["state"].values() for k, v in st.items() if k != "step"]
    denormal = sum(int(((v != 0) & (v.abs() < torch.finfo(torch.float32).tiny)).sum()) for v in moments)
    try:
        tr.optimizer.load_state_dict(ck["optimizer"])
    except ValueError as e:
        raise ValueError(f"{checkpoint}: its optimiser state does not fit the current update path of {cfg.method} "
                         f"(a run from an older version?): {e}") from e
    g = torch.Generator().manual_seed(0)
    times: dict[str, list[float]] = {"denormals_kept": [], "flushed": []}
    for _ in range(repeats):
        for key in times:
            tr.optimizer.load_state_dict(ck["optimizer"])
            with flush_denormals() if key == "flushed" else contextlib.nullcontext():
                t = time.perf_counter()
                _current_update(tr, g, updates)
                times[key].append(1000 * (time.perf_counter() - t) / updates)
    return {"checkpoint": str(checkpoint), "rl_episodes_done": ck["state"]["rl_episodes"],
            "adam_moment_entries": sum(v.numel() for v in moments), "adam_moment_entries_denormal": denormal,
            **{f"ms_per_update_{k}": float(np.median(v)) for k, v in times.items()}}


def bench_demos(n: int = 40) -> float:
    from rgl_agent.policies import ORCAPolicy

    cfg = TrainConfig()
    envs = make_envs(cfg.env, 4, action_type="continuous")
    orca = ORCAPolicy(envs[0].observation_space, envs[0].action_space, config=cfg.env, safety_margin=0.15)
    t = time.perf_counter()
    run_episodes(envs, list(range(60_000, 60_000 + n)), orca_chooser(orca, 1.0))
    return n / (time.perf_counter() - t)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python benchmarks/bench_training.py",
                                description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--updates", type=int, default=200)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--methods", nargs="*", default=list(METHODS))
    p.add_argument("--out", type=Path, default=RESULTS, help="folder of training_speed.json (default: %(default)s)")
    p.add_argument("--denormal-checkpoint", type=Path, default=None,
                   help="a run's last.pt: also measure updates from its Adam state with and without flushing denormals")
    p.add_argument("--value-frame", action="store_true",
                   help="also MP-RGL-Multistep with the robot-centric f_V (value_frame ablation): eager against fused")
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    res = {"demos_episodes_per_s": bench_demos(), "methods": {}}
    for m in a.methods:
        res["methods"][m] = bench_method(m, a.updates, a.repeats)
        print(m, json.dumps(res["methods"][m]), flush=True)
    if a.value_frame:
        res["value_frame_robot_centric"] = bench_value_frame(a.updates, a.repeats)
        print("value_frame_robot_centric", json.dumps(res["value_frame_robot_centric"]), flush=True)
    if a.denormal_checkpoint is not None:
        res["denormals"] = bench_denormals(a.denormal_checkpoint, a.updates, a.repeats)
        print("denormals", json.dumps(res["denormals"]), flush=True)
    ms = res["methods"].get("mp-rgl-multistep")
    if ms:
        il_updates = 45_650  # 50 epochs over the ~91k kept demonstration transitions (measured)
        act = ms["acting_epsilon_0.3"]["envs_4"]["episodes_per_s"]
        proj = {}
        for k in ("baseline", "current"):
            u = ms[f"ms_per_update_{k}"] / 1000
            proj[k] = {"il_s": 2000 / res["demos_episodes_per_s"] + il_updates * u,
                       "rl_s": 10_000 * (100 * u + 1 / act), "total_min": None}
            proj[k]["total_min"] = (proj[k]["il_s"] + proj[k]["rl_s"]) / 60
        # with the collection worker (async_collection) acting overlaps the updates: the slower of the two counts
        u = ms["ms_per_update_current"] / 1000
        rl = 10_000 * max(100 * u, 1 / act)
        proj["current_async_collection"] = {"il_s": proj["current"]["il_s"], "rl_s": rl,
                                            "total_min": (proj["current"]["il_s"] + rl) / 60}
        res["paper_schedule_projection_mp_rgl_multistep"] = proj
    res["machine"] = {"cpus": os.cpu_count(), "platform": platform.platform(), "torch": torch.__version__,
                      "torch_threads": 1, "loadavg_before": load0, "loadavg_after": os.getloadavg(),
                      "note": "shared machine: other users' processes were running; "
                              "compare ratios, not absolute numbers"}
    res["wall_s"] = time.perf_counter() - t0
    atomic_write(Path(a.out) / "training_speed.json", json.dumps(res, indent=2) + "\n")
    if "paper_schedule_projection_mp_rgl_multistep" in res:
        print(json.dumps(res["paper_schedule_projection_mp_rgl_multistep"], indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
