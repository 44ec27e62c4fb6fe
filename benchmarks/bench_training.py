"""Speed of the training loop: ms per update (batch 100) and episodes per second per phase.

    python benchmarks/bench_training.py [--updates 200] [--repeats 3] [--methods ...] [--value-frame]
        [--obstacle-nodes] [--mix [--mix-episodes 120]] [--out DIR]

Writes ``training_speed.json`` into ``--out`` (default: ``benchmarks/results`` beside this script).

Per method, interleaved in one process (one torch thread), so that the ratios survive a noisy
shared machine: ``baseline`` (the first working version: per-minibatch gathering, V through the
planner's shared-human path, per-parameter Adam loop, two separate graphs for MP-RGL),
``previous`` (the update path before SharedStepAdam and LM-SARL's hand-written gradients:
``torch.optim.Adam(fused=True)``, autograd for LM-SARL) and ``current`` (all minibatches of an
episode gathered at once, plain graph for single states, MP-RGL's two graphs stacked into one
pass, hand-written gradients for MP-RGL, RGL-Linear and LM-SARL, torch's fused Adam kernel called
once with one shared step counter); for MP-RGL and RGL-Linear also ``fused_autograd`` (the
stacked forward differentiated by autograd). Every time is given as wall-clock ms and as this
thread's CPU ms per update (``cpu_ms_...``: less sensitive to other processes on the machine).
Also: ORCA demonstration episodes/s, RL collection episodes/s with 1 and 4 envs (the planner
batched across envs), and per method the projection of the paper's schedule (45,450 IL + 1,000,000
RL updates) from the method's shipped full-schedule ``timing.json`` with its update time scaled by
the measured current / previous ratio (collection runs beside the updates: the slower counts).
``--compiled`` adds ``compiled`` (the current update under ``torch.compile``, ``compile_update``)
with the time its first update took (the compile) and its own projection. ``--obstacle-nodes``
measures only the value networks with obstacle nodes on a world mix with obstacles
(:func:`bench_obstacle_nodes`) and writes ``training_speed_obstacle_nodes.json``. ``--mix`` measures only
the padded against the shape-bucketed update on the generalist's mix (:func:`bench_mix`) and writes
``training_speed_mix.json``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
import torch

from crowdnav_env.atomic import atomic_write
from rgl_agent.evaluation.provenance import cpu_model, git_rev
from rgl_agent.rollout import make_envs, orca_chooser, planner_chooser, run_episodes
from rgl_agent.training.config import METHODS, TrainConfig
from rgl_agent.training.fused import FusedGraphs
from rgl_agent.training.memory import td_targets
from rgl_agent.training.sarl_grad import SARLGradients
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


def _previous_path(tr: Trainer) -> Trainer:
    """``tr`` switched to the update path before SharedStepAdam and SARLGradients: the same
    parameters under ``torch.optim.Adam(fused=True)``, and autograd for LM-SARL."""
    up = tr.updater
    params = list(up.optimizer.param_groups[0]["params"])
    up.optimizer = torch.optim.Adam(params, lr=up.optimizer.param_groups[0]["lr"], fused=True)
    if isinstance(up.fused, SARLGradients):
        up.fused = None
    return tr


def _timed(fn, updates: int) -> tuple[float, float]:
    """(wall-clock ms, this thread's CPU ms) per update of ``fn()``, which runs ``updates`` updates."""
    t, c = time.perf_counter(), time.thread_time()
    fn()
    return 1000 * (time.perf_counter() - t) / updates, 1000 * (time.thread_time() - c) / updates


def bench_method(method: str, updates: int, repeats: int, compiled: bool = False) -> dict:
    cfg = TrainConfig(method=method, il_episodes=40, il_epochs=0, rl_episodes=0, val_episodes=0, num_envs=8)
    cur = Trainer(cfg, None, progress=False).learn()
    prev = _previous_path(Trainer(cfg, None, progress=False).learn())
    base = Trainer(cfg.replace(fused_update=False), None, progress=False).learn()
    base_params = list(base.value_net.parameters()) + (list(base.motion_net.parameters()) if base.motion_net else [])
    base_opt = torch.optim.Adam(base_params, lr=1e-3, foreach=False)
    g = torch.Generator().manual_seed(0)
    paths = {"baseline": lambda: _baseline_update(base, base_opt, g, updates),
             "previous": lambda: _current_update(prev, g, updates),
             "current": lambda: _current_update(cur, g, updates)}
    if isinstance(cur.fused, FusedGraphs):
        paths["fused_autograd"] = lambda: _fused_autograd_update(prev, g, updates)
    compile_s = None
    if compiled:  # compile_update: the first update compiles (timed here), the rest run compiled
        comp = Trainer(cfg.replace(compile_update=True), None, progress=False).learn()
        t = time.perf_counter()
        _current_update(comp, g, 1)
        compile_s = time.perf_counter() - t
        paths["compiled"] = lambda: _current_update(comp, g, updates)
    _baseline_update(base, base_opt, g, 10)
    _current_update(prev, g, 10)
    _current_update(cur, g, 10)
    wall: dict[str, list[float]] = {k: [] for k in paths}
    cpu: dict[str, list[float]] = {k: [] for k in paths}
    for _ in range(repeats):
        for k, fn in paths.items():
            w, c = _timed(fn, updates)
            wall[k].append(w)
            cpu[k].append(c)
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
    med = {k: float(np.median(v)) for k, v in wall.items()}
    med_cpu = {k: float(np.median(v)) for k, v in cpu.items()}
    # per repeat, current / previous: both ran back to back, so each ratio saw the same load
    ratio = [c / p for c, p in zip(cpu["current"], cpu["previous"])]
    compiled_ratio = {}
    if compiled:
        r = [c / p for c, p in zip(cpu["compiled"], cpu["previous"])]
        compiled_ratio = {"cpu_compiled_over_previous": float(np.median(r)), "cpu_compiled_over_previous_per_repeat": r}
    return {**{f"ms_per_update_{k}": v for k, v in med.items()},
            **{f"cpu_ms_per_update_{k}": v for k, v in med_cpu.items()},
            "speedup": med["baseline"] / med["current"],
            "cpu_current_over_previous": float(np.median(ratio)),
            "cpu_current_over_previous_per_repeat": ratio,
            **compiled_ratio,
            **({"compiled_first_update_s": compile_s} if compiled else {}),
            "acting_epsilon_0.3": acting,
            "planning": {"depth": cur.policy.planner.depth, "width": cur.policy.planner.width}}


#: The shipped full-schedule runs' timing.json files (one folder per method and seed).
FULL_SCHEDULE_LOGS = Path(__file__).resolve().parent / "experiments" / "full_schedule" / "logs"


def project_full_schedule(method: str, ratio: float, logs: Path = FULL_SCHEDULE_LOGS) -> dict | None:
    """The paper's schedule for ``method`` projected from its fastest shipped full run with async
    collection (``rl_worker_collect_s`` > 0): IL demonstrations, validation and the learner's
    waits as measured; IL and RL update time times ``ratio`` (current / previous ms per update);
    RL takes the longer of the updates and the worker's collection (they run side by side).
    None if no such run is shipped."""
    runs = []
    for f in sorted(logs.glob(f"{method}-seed*/timing.json")):
        t = json.loads(f.read_text())
        if t.get("rl_worker_collect_s", 0) > 0:
            runs.append((f.parent.name, t))
    if not runs:
        return None

    def total_s(t: dict, r: float) -> float:
        rl = max(t["rl_update_s"] * r, t["rl_worker_collect_s"])
        return t["il_collect_s"] + t["il_train_s"] * r + rl + t["rl_collect_s"] + t["val_s"]

    name, t = min(runs, key=lambda nt: total_s(nt[1], 1.0))
    bound = "updates" if t["rl_update_s"] * ratio >= t["rl_worker_collect_s"] else "collection"
    return {"reference_run": name, "reference_rl_ms_per_update": t["rl_ms_per_update"],
            "reference_total_min": total_s(t, 1.0) / 60, "current_over_previous": ratio,
            "projected_rl_ms_per_update": t["rl_ms_per_update"] * ratio,
            "projected_total_min": total_s(t, ratio) / 60,
            "projected_rl_bound_by": bound}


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


#: The world mix of :func:`bench_obstacle_nodes` (``TrainConfig.worlds``): the paper's circle crossing
#: and the three worlds with obstacles, so that a minibatch mixes states with and without edges in range.
OBSTACLE_MIX = ((1, {"human_num": 5}), (1, {"env_id": "CrowdCorridor-v0"}), (1, {"env_id": "CrowdDoorway-v0"}),
                (1, {"env_id": "CrowdObstacles-v0"}))


def bench_obstacle_nodes(methods: list[str], updates: int, repeats: int, compiled: bool) -> dict:
    """CPU ms per update (batch 100) of value networks with obstacle nodes on :data:`OBSTACLE_MIX`
    (the memory filled by 40 ORCA episodes of the mix: humans padded to its largest count, edges to
    its largest edge count), interleaved in one process per method: ``obstacle_autograd`` (autograd on
    the eager networks: the path before the hand-written update covered obstacle nodes),
    ``obstacle_fused`` (the hand-written update), ``plain_fused`` (the same method without obstacle
    nodes) and with ``compiled`` also ``obstacle_compiled`` and ``plain_compiled`` (``compile_update``).
    Ratios are medians of per-repeat ratios to ``plain_compiled`` (or ``plain_fused``)."""
    out: dict = {"worlds": [[w, dict(st)] for w, st in OBSTACLE_MIX]}
    for method in methods:
        cfg = TrainConfig(method=method, il_episodes=40, il_epochs=0, rl_episodes=0, val_episodes=0, num_envs=8,
                          worlds=OBSTACLE_MIX)
        variants = {"obstacle_autograd": cfg.replace(obstacle_nodes=True, fused_update=False),
                    "obstacle_fused": cfg.replace(obstacle_nodes=True), "plain_fused": cfg}
        if compiled:
            variants.update(obstacle_compiled=cfg.replace(obstacle_nodes=True, compile_update=True),
                            plain_compiled=cfg.replace(compile_update=True))
        trainers = {k: Trainer(c, None, progress=False).learn() for k, c in variants.items()}
        g = torch.Generator().manual_seed(0)
        first_update_s = {}
        for k, tr in trainers.items():  # the compiled ones compile here
            t = time.perf_counter()
            _current_update(tr, g, 1)
            first_update_s[k] = time.perf_counter() - t
            _current_update(tr, g, 10)
        cpu: dict[str, list[float]] = {k: [] for k in trainers}
        for _ in range(repeats):
            for k, tr in trainers.items():
                cpu[k].append(_timed(lambda: _current_update(tr, g, updates), updates)[1])
        ref = "plain_compiled" if compiled else "plain_fused"
        mem = trainers["obstacle_fused"].memory
        real = mem.obstacle_mask[: len(mem)] > 0.5
        out[method] = {**{f"cpu_ms_per_update_{k}": float(np.median(v)) for k, v in cpu.items()},
                       **{f"cpu_{k}_over_{ref}": float(np.median([a / b for a, b in zip(v, cpu[ref])]))
                          for k, v in cpu.items() if k != ref},
                       "cpu_ms_per_update_per_repeat": cpu, "first_update_s": first_update_s,
                       "memory_rows": len(mem), "human_slots": mem.slots, "edge_slots": mem.obstacle_slots,
                       "real_edges_per_state_mean": float(real.sum(1).float().mean())}
        print(method, json.dumps(out[method]), flush=True)
    return out


#: The generalist's mix of worlds (``benchmarks/experiments/generalist/worlds.json``): 0 to 15 humans and
#: three worlds with obstacles, obstacle nodes on (:func:`bench_mix`).
GENERALIST_WORLDS = Path(__file__).resolve().parent / "experiments" / "generalist" / "worlds.json"


def _minibatch_shapes(tr: Trainer, idx: torch.Tensor) -> dict:
    """Real and padded value-graph nodes per state of the minibatches idx (U, B), and the buckets per minibatch."""
    from rgl_agent.training.buckets import slots_in_use

    up, m = tr.updater, tr.memory
    real_nodes, padded_nodes, buckets = [], [], []
    for i in idx:
        nodes = up.fused.obstacle_nodes(m.robot[i], *m.obstacles_of(i))
        real_nodes.append(1 + slots_in_use(m.mask[i]) + slots_in_use(nodes[1]))
        padded_nodes.append(1 + m.slots + nodes[1].shape[1])
        plan = up._bucket_plan(m.mask[i], nodes)
        buckets.append(1 if plan is None else len(plan.buckets))
    real = torch.cat(real_nodes).float()
    return {"real_nodes_per_state_mean": float(real.mean()), "real_nodes_per_state_max": float(real.max()),
            "padded_nodes_per_state_mean": float(np.mean(padded_nodes)),
            "buckets_per_minibatch_mean": float(np.mean(buckets)), "buckets_per_minibatch_max": int(max(buckets))}


def bench_mix(methods: list[str], updates: int, repeats: int, compiled: bool, episodes: int) -> dict:
    """CPU ms per update (batch 100) on the generalist's mix (:data:`GENERALIST_WORLDS`, obstacle nodes on),
    the memory filled by ``episodes`` ORCA demonstration episodes of the mix (humans padded to 15 slots,
    edges to the mix's most): ``padded`` (every minibatch padded, ``bucket_update=False``) against
    ``bucketed`` (shape buckets, :mod:`rgl_agent.training.buckets`), eager and with ``compiled`` also under
    ``compile_update``; interleaved in one process, every path on the same minibatches. Ratios are medians
    of per-repeat ratios bucketed / padded. Compiled: the compiles (torch._dynamo's unique graphs) counted
    over the warm-up and the timed updates, each compiled trainer's compiled shapes and the shapes it ran
    eagerly (:class:`~rgl_agent.training.compiled_update.CompiledUpdate`)."""
    from torch._dynamo.utils import counters

    worlds = json.loads(GENERALIST_WORLDS.read_text())
    out: dict = {"worlds": worlds, "memory_episodes": episodes}
    for method in methods:
        cfg = TrainConfig(method=method, il_episodes=episodes, il_epochs=0, rl_episodes=0, val_episodes=0,
                          num_envs=8, worlds=worlds, obstacle_nodes=True)
        first = Trainer(cfg.replace(bucket_update=False), None, progress=False).learn()
        variants = {"padded_eager": cfg.replace(bucket_update=False), "bucketed_eager": cfg}
        if compiled:
            variants.update(padded_compiled=cfg.replace(bucket_update=False, compile_update=True),
                            bucketed_compiled=cfg.replace(compile_update=True))
        trainers = {"padded_eager": first}
        for k, c in variants.items():
            if k not in trainers:
                tr = Trainer(c.replace(il_episodes=0), None, progress=False)
                tr.memory.load_state_dict(first.memory.state_dict())
                tr.policy.load_state_dict(first.policy.state_dict())
                trainers[k] = tr
        m = first.memory

        def run(tr: Trainer, idx: torch.Tensor) -> None:
            tr._train_on(idx, lambda i: td_targets(m.reward[i], m.next_value[i], m.done[i], tr.gamma))

        warm = torch.randint(0, len(m), (updates, 100), generator=torch.Generator().manual_seed(1))
        graphs0 = counters["stats"]["unique_graphs"]
        warm_s = {}
        for k, tr in trainers.items():  # the compiled ones compile here (each bucket shape once)
            t = time.perf_counter()
            run(tr, warm)
            warm_s[k] = time.perf_counter() - t
        graphs_warm = counters["stats"]["unique_graphs"] - graphs0
        cpu: dict[str, list[float]] = {k: [] for k in trainers}
        for r in range(repeats):
            idx = torch.randint(0, len(m), (updates, 100), generator=torch.Generator().manual_seed(100 + r))
            for k, tr in trainers.items():
                cpu[k].append(_timed(lambda: run(tr, idx), updates)[1])
        res = {**{f"cpu_ms_per_update_{k}": float(np.median(v)) for k, v in cpu.items()},
               "cpu_ms_per_update_per_repeat": cpu, "warmup_s": warm_s,
               **_minibatch_shapes(first, warm[: min(updates, 200)]),
               "memory_rows": len(m), "human_slots": m.slots, "edge_slots": m.obstacle_slots}
        for mode in ("eager", "compiled") if compiled else ("eager",):
            b, pd = cpu[f"bucketed_{mode}"], cpu[f"padded_{mode}"]
            res[f"cpu_bucketed_over_padded_{mode}"] = float(np.median([x / y for x, y in zip(b, pd)]))
        if compiled:
            res["compiled_graphs_warmup"] = graphs_warm
            res["compiled_graphs_timed"] = counters["stats"]["unique_graphs"] - graphs0 - graphs_warm
            res["compiled_bucket_shapes"] = sorted(trainers["bucketed_compiled"].updater._compiled.bucket_shapes)
            # every compiled function (one per shape) and the shapes run eagerly, with why
            for k in ("padded_compiled", "bucketed_compiled"):
                comp = trainers[k].updater._compiled
                res[f"compiled_shapes_{k}"] = comp.compiled_shapes
                res[f"eager_shapes_{k}"] = {" ".join(map(str, key)): why for key, why in comp.eager_shapes.items()}
        out[method] = res
        print(method, json.dumps(res), flush=True)
    return out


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
    run_episodes(envs, list(range(60_000, 60_000 + n)), orca_chooser(orca))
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
    p.add_argument("--compiled", action="store_true",
                   help="also the current update under torch.compile (compile_update=True; compiles once per method)")
    p.add_argument("--value-frame", action="store_true",
                   help="also MP-RGL-Multistep with the robot-centric f_V (value_frame ablation): eager against fused")
    p.add_argument("--obstacle-nodes", action="store_true",
                   help="only the value networks with obstacle nodes of --methods (rgl-linear and the mp-rgl ones) "
                        "on a world mix with obstacles, written to training_speed_obstacle_nodes.json")
    p.add_argument("--mix", action="store_true",
                   help="only the padded against the shape-bucketed update of --methods (rgl-linear and the mp-rgl "
                        "ones) on the generalist's mix of worlds, written to training_speed_mix.json")
    p.add_argument("--mix-episodes", type=int, default=120,
                   help="--mix: ORCA demonstration episodes of the mix in the memory (default: %(default)s)")
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    if a.obstacle_nodes:
        return _main_obstacle_nodes(a, argv)
    if a.mix:
        methods = [m for m in a.methods if m != "lm-sarl-linear"]  # LM-SARL has no obstacle nodes or buckets
        load0, t0 = os.getloadavg(), time.perf_counter()
        res = bench_mix(methods, a.updates, a.repeats, a.compiled, a.mix_episodes)
        _write_result(res, Path(a.out) / "training_speed_mix.json", argv, load0, t0)
        return 0
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    res = {"demos_episodes_per_s": bench_demos(), "methods": {}}
    for m in a.methods:
        res["methods"][m] = bench_method(m, a.updates, a.repeats, a.compiled)
        print(m, json.dumps(res["methods"][m]), flush=True)
    res["full_schedule_projection"] = {m: project_full_schedule(m, r["cpu_current_over_previous"])
                                       for m, r in res["methods"].items()}
    if a.compiled:
        res["full_schedule_projection_compiled"] = {
            m: project_full_schedule(m, r["cpu_compiled_over_previous"]) for m, r in res["methods"].items()}
    print("full_schedule_projection", json.dumps(res["full_schedule_projection"], indent=2), flush=True)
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
    _write_result(res, Path(a.out) / "training_speed.json", argv, load0, t0)
    if "paper_schedule_projection_mp_rgl_multistep" in res:
        print(json.dumps(res["paper_schedule_projection_mp_rgl_multistep"], indent=2))
    return 0


def _main_obstacle_nodes(a: argparse.Namespace, argv: list[str] | None) -> int:
    methods = [m for m in a.methods if m != "lm-sarl-linear"]  # LM-SARL has no obstacle nodes
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    res = bench_obstacle_nodes(methods, a.updates, a.repeats, a.compiled)
    _write_result(res, Path(a.out) / "training_speed_obstacle_nodes.json", argv, load0, t0)
    return 0


def _write_result(res: dict, path: Path, argv: list[str] | None, load0: tuple[float, float, float], t0: float) -> None:
    """Add the command, commit, machine and wall time (since perf_counter ``t0``) to ``res`` and write
    it to ``path`` atomically."""
    res["command"] = "python benchmarks/bench_training.py " + " ".join(sys.argv[1:] if argv is None else argv)
    res["commit"] = git_rev(__file__)
    res["machine"] = {"cpus": os.cpu_count(), "cpu_model": cpu_model(), "platform": platform.platform(),
                      "torch": torch.__version__,
                      "torch_threads": 1, "loadavg_before": load0, "loadavg_after": os.getloadavg(),
                      "note": "shared machine: other users' processes were running; "
                              "compare ratios, not absolute numbers"}
    res["wall_s"] = time.perf_counter() - t0
    atomic_write(path, json.dumps(res, indent=2) + "\n")


if __name__ == "__main__":
    raise SystemExit(main())
