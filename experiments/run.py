"""Re-run one of the paper's tables: train and evaluate every cell, then write CSV, Markdown, plots.

    python -m experiments.run TABLE [--dataset KIND] [--path ROOT] [--scale smoke|reduced|paper]
    python -m experiments.run all --dataset twin --path data/twin --scale reduced
    python -m experiments.run --list
    python -m experiments.run all --dataset jacquard --path /shared/jacquard --scale paper --ray auto --cpus-per-cell 8

TABLE is a config in ``experiments/configs`` or ``all``; the work is done by
``experiments.tables`` (configs, cells, runs, outputs). Exit status: 0 done, 1 a cell failed
(the finished ones are still tabulated), 2 bad input (unknown table, bad config, missing
dataset path).  ``--ray ADDRESS`` trains the cells as Ray tasks, each distinct run once, on
workers of ``--cpus-per-cell`` CPUs (docs/cluster.md).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import List, Optional

from experiments.tables import (BASE_CONFIG, CONFIG_DIR, DATASETS, SCALES, Plan, cell_state,
                                cells, load_base, load_table, parse_fractions, run_plans,
                                table_names, train_argv)
from twin.cluster import ClusterError, add_ray_argument, ray_problem
from twin.validation import ConfigError

DEFAULT_OUT = Path(__file__).resolve().parent / "runs"


def build_parser() -> argparse.ArgumentParser:
    """Command-line options of ``python -m experiments.run``."""
    ap = argparse.ArgumentParser(prog="python -m experiments.run",
                                 description="Re-run a table of the paper: train and evaluate "
                                             "each cell, write CSV, Markdown and bar plots.")
    ap.add_argument("table", nargs="?", help="table config name (see --list) or 'all'")
    ap.add_argument("--dataset", choices=DATASETS, default=None,
                    help="dataset kind (default: the table's, cornell or jacquard)")
    ap.add_argument("--path", default=None, help="dataset root (not for synthetic)")
    ap.add_argument("--scale", choices=SCALES, default="reduced",
                    help="paper: the paper's protocol; reduced: CPU-sized; smoke: plumbing")
    ap.add_argument("--out", default=str(DEFAULT_OUT),
                    help="output root; a table goes to OUT/<table>/<dataset>/<scale>")
    ap.add_argument("--config-dir", default=str(CONFIG_DIR),
                    help="folder of base.yaml and the table configs")
    ap.add_argument("--workers", type=int, default=0, help="DataLoader worker processes")
    ap.add_argument("--no-bf16", action="store_true", help="fp32 even where bf16 is fast")
    ap.add_argument("--cpu", action="store_true", help="stay on the CPU even if CUDA is there")
    ap.add_argument("--splits", default=None,
                    help="run only these train fractions, comma-separated (e.g. 0.9); the "
                         "outputs still show every finished cell")
    ap.add_argument("--k", default=None,
                    help="run only these K, comma-separated fractions; 'dense' selects the "
                         "base models (e.g. 0.1,dense)")
    ap.add_argument("--models", default=None,
                    help="run only these models, comma-separated (e.g. grconvnet,sparse-ginnet)")
    ap.add_argument("--list", action="store_true", help="list the tables and exit")
    ap.add_argument("--cpus-per-cell", type=int, default=1,
                    help="--ray: CPUs (torch threads) each training run holds (default 1)")
    add_ray_argument(ap, "the cells (one training run each)")
    ap.add_argument("--dry-run", action="store_true",
                    help="print each cell's folder, state and training command; run nothing")
    return ap


def _fail(msg: str) -> int:
    print(f"experiments.run: error: {msg}", file=sys.stderr)
    return 2


def main(argv: Optional[List[str]] = None) -> int:
    """Run the command line; returns the exit status (0 done, 1 a cell failed, 2 bad input)."""
    args = build_parser().parse_args(argv)
    config_dir = Path(args.config_dir)
    names = table_names(config_dir)
    if args.list:
        for n in names:
            print(n)
        return 0
    if args.table is None:
        return _fail(f"name a table: {', '.join(names)} or all")
    if args.table != "all" and args.table not in names:
        return _fail(f"unknown table {args.table!r}; tables: {', '.join(names)} or all")
    if args.workers < 0:
        return _fail("--workers must be >= 0")
    if args.cpus_per_cell < 1:
        return _fail(f"--cpus-per-cell must be >= 1, got {args.cpus_per_cell}")
    problem = ray_problem(args.ray)
    if problem:
        return _fail(problem)
    try:
        base = load_base(config_dir / BASE_CONFIG)
        tables = [load_table(config_dir / f"{n}.yaml", base)
                  for n in (names if args.table == "all" else [args.table])]
    except ConfigError as e:
        return _fail(str(e))
    if args.table == "all":
        if args.dataset is None:
            return _fail("'all' needs --dataset (cornell and jacquard run the tables of that "
                         "dataset; twin and synthetic run every table)")
        if args.dataset in ("cornell", "jacquard"):
            # One real dataset root serves only the tables measured on that dataset.
            skipped = [t.name for t in tables if t.dataset != args.dataset]
            tables = [t for t in tables if t.dataset == args.dataset]
            if skipped:
                print(f"experiments.run: {args.dataset}: not running {', '.join(skipped)} "
                      f"(tables of another dataset)", file=sys.stderr)
    try:
        only_splits = parse_fractions(args.splits, "--splits")
        only_ks = parse_fractions(args.k, "--k", allow_dense=True)
    except ValueError as e:
        return _fail(str(e))
    only_models = None
    if args.models is not None:
        from twin.nets import MODEL_NAMES  # torch: not for --help, --list or a bad input
        only_models = tuple(m.strip() for m in args.models.split(","))
        bad = [m for m in only_models if m not in MODEL_NAMES]
        if bad:
            return _fail(f"--models: unknown {', '.join(map(repr, bad))}; "
                         f"models: {', '.join(MODEL_NAMES)}")
    plans = []
    for t in tables:
        dataset = args.dataset or t.dataset
        path = None
        if dataset != "synthetic":
            if args.path is None:
                return _fail(f"--path is required for --dataset {dataset} (table {t.name})")
            if not Path(args.path).exists():
                return _fail(f"dataset path not found: {args.path}")
            path = str(Path(args.path).resolve())
        plans.append(Plan(table=t, dataset=dataset, path=path, scale=base.scales[args.scale],
                          out=Path(args.out).resolve() / t.name / dataset / args.scale,
                          workers=args.workers, bf16=not args.no_bf16, cpu=args.cpu,
                          only_splits=only_splits, only_ks=only_ks,
                          only_models=only_models))
    if args.dry_run:
        for plan in plans:
            for cell in filter(plan.selects, cells(plan.table)):
                print(f"{plan.cell_dir(cell)}\t{cell_state(plan, cell)}\t"
                      f"python -m twin.train {' '.join(train_argv(plan, cell))}")
        return 0
    # Every plan runs even after one fails: each tabulates what it finished.
    try:
        failed = [r["failed"] for r in run_plans(plans, ray=args.ray, cpus_per_cell=args.cpus_per_cell)]
    except ClusterError as e:
        return _fail(str(e))
    return 1 if any(failed) else 0


if __name__ == "__main__":
    raise SystemExit(main())
