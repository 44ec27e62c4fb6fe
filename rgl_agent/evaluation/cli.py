"""crowdnav-bench: ORCA, LM-SARL-Linear, RGL-Linear and MP-RGL on the paper's protocol (Table 1).

By default every method runs from its shipped checkpoints (all shipped training seeds) on the 500
test seeds of CrowdCircle-v0, and the table is written with the paper's numbers beside ours:

    crowdnav-bench                                  # the default table
    crowdnav-bench --methods orca mp-rgl-multistep --episodes 100
    crowdnav-bench --human-num 10 --robot-visible --split val
    crowdnav-bench --checkpoint mp-rgl-multistep=runs/x/best.safetensors
    crowdnav-bench --suite generalisation --episodes 100   # every method over the worlds of docs/worlds.md
    crowdnav-bench --suite generalisation --methods rgl-linear --variants generalist
    crowdnav-bench --suite generalisation --methods rgl-linear --variants generalist \
        --checkpoint rgl-linear:generalist=runs/generalist/rgl-linear-generalist-seed0/best.safetensors

Rows are (method, checkpoint variant): the specialists (trained in the paper's setting) by default,
and with ``--suite`` every variant shipped (``rgl_agent.pretrained.VARIANTS``, e.g. the generalists
trained on a mix of worlds), labelled ``RGL-Linear (generalist)``.

Outputs, each written atomically under ``--out`` (default ``./crowdnav-results/table1``):
``table.md`` (paper layout, ours beside the paper's), ``summary.json`` (per row and per training
seed), ``episodes.csv`` and ``episodes.json`` (one record per episode), ``table.png`` (bar chart).
With ``--suite`` (default ``./crowdnav-results/<suite>``): ``suite.md`` (method x world, per metric),
``suite.json``, ``episodes.json``, ``suite.png`` (heat maps).

Every (world, policy, chunk of 25 seeds) of a run goes through one pool of workers (or one Ray run),
and every finished chunk is written to ``OUT/chunks/`` at once, keyed by everything that determines
its episodes (row, method, variant, training seed, policy settings, the sha256 of the checkpoint
file, the full env settings, the seeds, the case set, the package version). A run that was killed
resumes with ``--resume``: the chunks whose key matches are reused, only the others run, and the
outputs equal those of an uninterrupted run:

    crowdnav-bench --suite generalisation --resume      # again after a kill: runs what is missing

Without ``--resume`` every chunk runs again and replaces its file (a note on stderr says when
``OUT/chunks`` holds chunks of an earlier run): nothing of an earlier run is mixed in unasked. A
damaged chunk file (truncated, or not matching its key) is never trusted: its chunk runs again.
The key cannot see a code change that alters episodes without a version bump: results of another
commit belong in another ``--out``.
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections import defaultdict
from pathlib import Path
from typing import Any, Sequence

import crowdnav_env
from crowdnav_env.atomic import atomic_write
from crowdnav_env.config import CrowdNavConfig

from ..cli_common import ArgumentParser, CLIError, existing_file, int_at_least, run, writable_dir
from ..pretrained import VARIANTS
from .chunk_store import ChunkStore
from .evaluate import BACKENDS, CASES, EvalJob, Evaluation, case_seeds, check_jobs, plan_chunks, run_plan
from .provenance import git_rev, machine_line
from .resolve import PolicySpec
from .suite import SUITES, suite_jobs, suite_result, write_suite
from .table import aggregate, bar_chart_png, markdown_table, records_csv

__all__ = ["main", "build_parser", "default_specs", "default_rows", "parse_checkpoints", "add_policy_arguments",
           "policy_specs", "first_seeds", "pretrained_seeds",
           "shipped_methods", "LEARNED", "ALL_METHODS", "DEFAULT_OUT", "CHUNK_DIR"]

LEARNED = ("lm-sarl-linear", "rgl-linear", "mp-rgl-onestep", "mp-rgl-multistep", "mp-rgl-rc", "ppo-rgl")
ALL_METHODS = ("orca",) + LEARNED
#: A row group: (method, checkpoint variant); ORCA's variant is always the default.
Row = tuple[str, str]


def shipped_methods(variant: str = "specialist") -> list[str]:
    """ORCA and every learned method with a shipped checkpoint of ``variant`` (default: the
    specialists, Table 1's default rows)."""
    from rgl_agent.pretrained import available

    shipped = available(variant)
    return ["orca"] + [m for m in LEARNED if shipped.get(m)]


ORCA_ENV = {"action_type": "continuous"}  # ORCA is a velocity controller
DEFAULT_OUT = Path("crowdnav-results") / "table1"
#: The folder under ``--out`` that keeps every finished chunk (``rgl_agent.evaluation.chunk_store``).
CHUNK_DIR = "chunks"


def pretrained_seeds(method: str, variant: str = "specialist") -> list[int]:
    """Training seeds of the checkpoints shipped for ``method`` in ``variant``."""
    from rgl_agent.pretrained import available

    seeds = available(variant).get(method, [])
    if not seeds:
        what = repr(method) if variant == "specialist" else f"{method!r} (variant {variant!r})"
        raise FileNotFoundError(f"no pretrained checkpoint is shipped for {what}; train one with crowdnav-train")
    return seeds


def default_rows(methods: Sequence[str] | None, variants: Sequence[str] | None, suite: bool) -> list[Row]:
    """The (method, variant) row groups to run, ORCA once.

    ``variants`` None: the specialists for the table, every variant for a suite, each learned
    method keeping those it ships (a named method that ships none of them -> FileNotFoundError);
    named variants are kept whether shipped or not (a missing checkpoint fails when its rows are
    built, or a ``--checkpoint`` file stands in). ``methods`` None: ORCA and every learned method
    that ships a checkpoint of one of the variants."""
    from rgl_agent.pretrained import available_variants, check_variant

    chosen = list(variants) if variants is not None else (list(VARIANTS) if suite else ["specialist"])
    for v in chosen:
        check_variant(v)
    shipped = available_variants()
    if methods is None:
        methods = ["orca"] + [m for m in LEARNED if any(shipped[v].get(m) for v in chosen)]
    rows: list[Row] = []
    for method in methods:
        if method == "orca":
            rows.append(("orca", "specialist"))
            continue
        kept = chosen if variants is not None else [v for v in chosen if shipped[v].get(method)]
        if not kept:
            raise FileNotFoundError(f"no pretrained checkpoint is shipped for {method!r} in variant(s) {chosen}; "
                                    "train one with crowdnav-train")
        rows.extend((method, v) for v in kept)
    return rows


def default_specs(rows: Sequence[Row | str], checkpoints: dict[Row, list[str]], train_seeds: list[int] | None,
                  orca_margins: Sequence[float]) -> list[PolicySpec]:
    """The specs to run: ORCA once per margin, each learned (method, variant) once per checkpoint
    (its files from ``checkpoints``, else the shipped ones of ``train_seeds``, default all
    shipped). A ``rows`` entry may be a bare method (its specialist). ``checkpoints`` of a row not
    in ``rows`` are run after them."""
    pairs = [(r, "specialist") if isinstance(r, str) else tuple(r) for r in rows]
    pairs += [r for r in checkpoints if r not in pairs]
    specs = []
    for method, variant in pairs:
        if method == "orca":
            for margin in orca_margins:
                label = "orca" if margin == 0 else f"orca (margin {margin:g})"
                specs.append(PolicySpec("orca", label=label, policy_kwargs={"safety_margin": margin},
                                        env_overrides=ORCA_ENV))
        elif (method, variant) in checkpoints:
            specs.extend(PolicySpec(method, checkpoint=path, train_seed=k, variant=variant)
                         for k, path in enumerate(checkpoints[(method, variant)]))
        else:
            seeds = train_seeds if train_seeds is not None else pretrained_seeds(method, variant)
            specs.extend(PolicySpec(method, train_seed=s, variant=variant) for s in seeds)
    return specs


def _parse_set(items: Sequence[str]) -> dict[str, Any]:
    out = {}
    for item in items:
        if "=" not in item:
            raise CLIError(f"--set expects KEY=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        try:
            out[k] = json.loads(v)
        except json.JSONDecodeError:
            out[k] = v
    return out


def parse_checkpoints(items: Sequence[str]) -> dict[Row, list[str]]:
    """``METHOD[:VARIANT]=PATH`` items -> {(method, variant): [paths]} (variant default specialist)."""
    out: dict[Row, list[str]] = defaultdict(list)
    for item in items:
        if "=" not in item:
            raise CLIError(f"--checkpoint expects METHOD[:VARIANT]=PATH, got {item!r}")
        key, p = item.split("=", 1)
        m, _, variant = key.partition(":")
        variant = variant or "specialist"
        if m not in LEARNED:
            raise CLIError(f"--checkpoint {item}: unknown method {m!r}; valid are {list(LEARNED)}")
        if variant not in VARIANTS:
            raise CLIError(f"--checkpoint {item}: unknown variant {variant!r}; valid are {list(VARIANTS)}")
        out[(m, variant)].append(str(existing_file(p, f"--checkpoint {key}=")))
    return dict(out)


def add_policy_arguments(ap: ArgumentParser, variants_default: str, orca_margins: Sequence[float]) -> None:
    """The options that name the policies (``--methods``, ``--train-seeds``, ``--variants``, ``--checkpoint``,
    ``--orca-margins``), as :func:`policy_specs` reads them; ``variants_default`` says in the help what no
    ``--variants`` means, ``orca_margins`` (m) is ``--orca-margins``' default."""
    ap.add_argument("--methods", nargs="+", default=None, choices=ALL_METHODS, metavar="METHOD",
                    help=f"subset of {list(ALL_METHODS)} (default: ORCA and every method with a shipped checkpoint)")
    ap.add_argument("--train-seeds", type=int_at_least(0), nargs="+", default=None,
                    help="training seeds of the shipped checkpoints (default: all shipped)")
    ap.add_argument("--variants", nargs="+", default=None, choices=VARIANTS, metavar="VARIANT",
                    help=f"checkpoint variants of the learned methods, of {list(VARIANTS)} "
                         f"(default: {variants_default})")
    ap.add_argument("--checkpoint", nargs="*", default=[], metavar="METHOD[:VARIANT]=PATH",
                    help="evaluate these policy files instead of the shipped ones of that method and variant "
                         "(repeat for several seeds)")
    ap.add_argument("--orca-margins", type=float, nargs="+", default=list(orca_margins),
                    help="ORCA safety margins (m) to report")


def policy_specs(args, suite: bool) -> list[PolicySpec]:
    """The specs the options of :func:`add_policy_arguments` name (``suite``: the suite's default rows, every
    shipped variant); a negative ORCA margin is refused."""
    if any(m < 0 for m in args.orca_margins):
        raise CLIError(f"--orca-margins must be >= 0 m, got {args.orca_margins}")
    return default_specs(default_rows(args.methods, args.variants, suite=suite), parse_checkpoints(args.checkpoint),
                         args.train_seeds, args.orca_margins)


def first_seeds(seeds: Sequence[int], episodes: int | None, split: str) -> list[int]:
    """The first ``episodes`` of a split's ``seeds`` (None: all of them); more than the split has is refused."""
    if episodes is None:
        return list(seeds)
    if episodes > len(seeds):
        raise CLIError(f"--episodes must be in [1, {len(seeds)}] for split {split!r}, got {episodes}")
    return list(seeds[:episodes])


def build_parser() -> ArgumentParser:
    ap = ArgumentParser(prog="crowdnav-bench", description=__doc__.split("\n\n")[0])
    ap.add_argument("--env", default=None, choices=sorted(crowdnav_env.ENV_IDS),
                    help="registered env id (default CrowdCircle-v0)")
    ap.add_argument("--human-num", type=int_at_least(0), default=None, help="humans in the crowd (default 5)")
    ap.add_argument("--suite", default=None, choices=sorted(SUITES),
                    help="instead of one env: every method over a suite of worlds (method x world tables)")
    ap.add_argument("--robot-visible", action="store_true", help="humans see and avoid the robot")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                    help="any other env setting (a CrowdNavConfig field), e.g. time_limit=40")
    ap.add_argument("--split", default="test", choices=["test", "val"], help="seed split (default test: 500 seeds)")
    ap.add_argument("--cases", default="seeds", choices=CASES,
                    help="seeds: the benchmark's seeded episodes; legacy: the original code's own 500 test / 100 "
                         "val cases (add --set legacy=true for the originals' step rules too)")
    ap.add_argument("--episodes", type=int_at_least(1), default=None, help="first N seeds of the split (default: all)")
    add_policy_arguments(ap, variants_default="specialist; with --suite every variant shipped",
                         orca_margins=(0.0, 0.2))
    ap.add_argument("--workers", type=int_at_least(1), default=None, help="worker processes (default: all cores)")
    ap.add_argument("--backend", default="local", choices=BACKENDS,
                    help="local worker processes, or Ray tasks (pip install 'crowdnav-rgl[distributed]')")
    ap.add_argument("--ray-address", default=None,
                    help="with --backend ray: the cluster to join (default: a local one)")
    ap.add_argument("--out", type=Path, default=None,
                    help=f"output folder (default ./{DEFAULT_OUT}, or ./crowdnav-results/<suite> with --suite)")
    ap.add_argument("--resume", action="store_true",
                    help=f"reuse the finished chunks under OUT/{CHUNK_DIR} whose key (policy and its checkpoint's "
                         "sha256, env settings, seeds, cases, package version) matches, and run only the rest; "
                         "without it every chunk runs again (a note says when earlier chunks are there) and "
                         "replaces its file")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    return ap


def _body(argv: Sequence[str] | None) -> int:
    args = build_parser().parse_args(argv)
    if args.suite is not None:
        return _suite_body(args, argv)
    args.env = args.env or "CrowdCircle-v0"
    args.human_num = 5 if args.human_num is None else args.human_num
    args.out = DEFAULT_OUT if args.out is None else args.out
    env_kwargs = {**crowdnav_env.ENV_IDS[args.env], "human_num": args.human_num, "robot_visible": args.robot_visible,
                  **_parse_set(args.set)}
    config = CrowdNavConfig.from_kwargs(**env_kwargs)  # validates every setting before any work
    seeds = first_seeds(case_seeds(args.cases, args.split), args.episodes, args.split)
    specs = policy_specs(args, suite=False)
    out = writable_dir(args.out)
    t0 = time.perf_counter()
    evaluations, chunk_counts = _evaluate_resumably([EvalJob(spec, env_kwargs, tuple(seeds)) for spec in specs],
                                                    args, out, "crowdnav-bench")
    records = [r for e in evaluations for r in e.records]
    summary = aggregate(records, config)
    meta = {
        "command": "crowdnav-bench " + " ".join(sys.argv[1:] if argv is None else argv),
        "env_id": args.env,
        "human_num": args.human_num,
        "robot_visible": args.robot_visible,
        "changed": sorted(_parse_set(args.set)),
        "env_kwargs": env_kwargs,
        "split": args.split,
        "cases": args.cases,
        "episodes": len(seeds),
        "workers": args.workers or os.cpu_count(),
        "backend": args.backend,
        "chunks": chunk_counts,
        "wall_s": time.perf_counter() - t0,
        "machine": machine_line(),
        "git": git_rev(Path(__file__)),
        "date": time.strftime("%Y-%m-%d"),
    }
    atomic_write(out / "episodes.json", json.dumps(records, indent=1))
    atomic_write(out / "episodes.csv", records_csv(records))
    atomic_write(out / "summary.json", json.dumps({"meta": meta, "rows": summary}, indent=2))
    try:
        atomic_write(out / "table.png", bar_chart_png(summary, meta))
    except ImportError:
        print("crowdnav-bench: matplotlib is missing, no table.png (pip install 'crowdnav-rgl[render]')",
              file=sys.stderr)
    table = markdown_table(summary, meta)
    atomic_write(out / "table.md", table)  # last: its presence means the run completed
    print(table)
    return 0


def _evaluate_resumably(jobs: list[EvalJob], args, out: Path, desc: str) -> tuple[list[Evaluation], dict[str, int]]:
    """The jobs' evaluations through one pool, every finished chunk kept under ``out/chunks`` and,
    with ``--resume``, the matching ones reused; one progress bar over every episode (the reused
    ones counted from the start). Returns the evaluations and ``{"total", "reused"}`` chunk counts."""
    check_jobs(jobs)  # a bad method or a missing checkpoint fails before any work
    store = ChunkStore(out / CHUNK_DIR, resume=args.resume)
    earlier = store.files()
    if earlier and not args.resume:
        print(f"crowdnav-bench: {store.folder} holds {len(earlier)} chunk file(s) of an earlier run; running every "
              "chunk again (--resume reuses the matching ones)", file=sys.stderr)
    plan = plan_chunks(jobs, args.cases, store)
    for name, why in store.rejected:
        print(f"crowdnav-bench: chunk file {name} is not trusted ({why}): running that chunk again", file=sys.stderr)
    if args.resume:
        print(f"crowdnav-bench: resuming: {len(plan.stored)} of {len(plan.tasks)} chunks ({plan.reused_episodes} of "
              f"{plan.episodes} episodes) reused from {store.folder}", file=sys.stderr)
    bar = None
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(total=plan.episodes, initial=plan.reused_episodes, unit="ep", desc=desc)
    try:
        evaluations = run_plan(plan, workers=args.workers, backend=args.backend,
                               progress=bar.update if bar else None, ray_address=args.ray_address)
    finally:
        if bar:
            bar.close()
    return evaluations, {"total": len(plan.tasks), "reused": len(plan.stored)}


def _suite_body(args, argv: Sequence[str] | None) -> int:
    """``--suite``: the methods over the suite's worlds (each world's own settings)."""
    given = [opt for opt, value in (("--env", args.env), ("--human-num", args.human_num),
                                    ("--robot-visible", args.robot_visible or None), ("--set", args.set or None),
                                    ("--cases", None if args.cases == "seeds" else args.cases)) if value is not None]
    if given:
        raise CLIError(f"--suite {args.suite} sets each world itself; drop {' '.join(given)}")
    worlds = SUITES[args.suite]
    seeds = first_seeds(case_seeds("seeds", args.split), args.episodes, args.split)
    specs = policy_specs(args, suite=True)
    out = writable_dir(args.out if args.out is not None else Path("crowdnav-results") / args.suite)
    t0 = time.perf_counter()
    evaluations, chunk_counts = _evaluate_resumably(suite_jobs(specs, worlds, seeds), args, out,
                                                    f"crowdnav-bench {args.suite}")
    result = suite_result(worlds, evaluations)
    meta = {"command": "crowdnav-bench " + " ".join(sys.argv[1:] if argv is None else argv), "suite": args.suite,
            "split": args.split, "episodes": len(seeds), "workers": args.workers or os.cpu_count(),
            "backend": args.backend, "chunks": chunk_counts, "wall_s": time.perf_counter() - t0,
            "machine": machine_line(), "git": git_rev(Path(__file__)), "date": time.strftime("%Y-%m-%d")}
    print(write_suite(out, result, worlds, meta))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run("crowdnav-bench", _body, argv)


if __name__ == "__main__":
    raise SystemExit(main())
