"""Running a table: each selected cell is trained (``twin.train.main``, into the cell's folder)
and evaluated (``twin.evaluate.main --json``), its record written to ``eval.json``; finished
cells are skipped, interrupted ones resumed, and a cell whose identical training run finished
under another table is taken from there. torch is imported only when a cell runs.
"""
from __future__ import annotations

import contextlib
import io
import json
import os
import sys
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

from experiments.tables.planner import Cell, Plan, cells, evaluate_argv, train_argv
from experiments.tables.render import write_outputs


class RunError(Exception):
    """A cell could not be trained or evaluated (the message names its folder)."""


def cell_state(plan: Plan, cell: Cell) -> str:
    """'finished' (its eval.json exists), 'resume' (a last.pt but no eval.json) or 'to run'."""
    d = plan.cell_dir(cell)
    return ("finished" if (d / "eval.json").is_file() else
            "resume" if (d / "last.pt").is_file() else "to run")


def _cell_spec(plan: Plan, cell: Cell) -> dict:
    """What identifies a cell's run: table, data, scale, cell and the training command, less
    the folder (--out) and the machine options (--workers, --no-bf16, --cpu), which may change
    between resumed runs."""
    argv = train_argv(plan, cell)
    keep, i = [], 0
    while i < len(argv):
        if argv[i] in ("--workers", "--out"):
            i += 2
            continue
        if argv[i] not in ("--no-bf16", "--cpu"):
            keep.append(argv[i])
        i += 1
    # The model's default options (init scales etc.) belong to the run too: a finished cell made
    # under other defaults is another configuration, not one to reuse or resume.
    from twin.nets import model_options  # torch: imported only when a cell is run

    options = json.loads(json.dumps(model_options(cell.model)))
    return {"table": plan.table.name, "dataset": plan.dataset, "path": plan.path,
            "scale": plan.scale.name, "cell": asdict(cell), "train_argv": keep,
            "model_options": options}


def _check_same_spec(d: Path, spec: dict) -> None:
    """Raise RunError if the cell folder ``d`` holds a run of another configuration."""
    spec_file = d / "cell.json"
    if not spec_file.is_file():
        return
    old = json.loads(spec_file.read_text())
    if old != spec:
        diff = sorted(k for k in set(old) | set(spec) if old.get(k) != spec.get(k))
        raise RunError(f"{d}: holds a run of another configuration ({spec_file}; differs in "
                       f"{', '.join(diff)}); remove the folder or choose another --out")


def _same_run(a: dict, b: dict) -> bool:
    """Two cell specs describe the same training run (they may belong to different tables)."""
    drop = ("table",)
    return ({k: v for k, v in a.items() if k not in drop}
            == {k: v for k, v in b.items() if k not in drop})


def find_finished_twin(plan: Plan, cell: Cell, spec: dict) -> Optional[Path]:
    """The eval.json of a finished cell of another table under the same output root, dataset and
    scale whose training run is identical (same model, K, split, data and command), or None.
    Tables share cells (e.g. the K sweep at 90-10), so each run is trained once."""
    root = plan.out.parent.parent.parent  # <out>/<table>/<dataset>/<scale> -> <out>
    for f in sorted(root.glob(f"*/{plan.out.parent.name}/{plan.out.name}/{cell.name}/eval.json")):
        if f.parent == plan.cell_dir(cell) or "reused_from" in json.loads(f.read_text()):
            continue
        other = f.parent / "cell.json"
        if other.is_file() and _same_run(json.loads(other.read_text()), spec):
            return f
    return None


def run_cell(plan: Plan, cell: Cell, log=None) -> Tuple[dict, bool]:
    """Train and evaluate one cell unless its eval.json exists.

    Returns:
        (the eval.json record, True if it was run now / False if it was already finished).

    Raises:
        RunError: the folder holds a different cell, or training/evaluation failed.
    """
    from twin import evaluate, train

    log = log or sys.stderr
    d = plan.cell_dir(cell)
    done = d / "eval.json"
    spec = _cell_spec(plan, cell)
    if done.is_file():
        _check_same_spec(d, spec)
        return json.loads(done.read_text()), False
    twin_cell = find_finished_twin(plan, cell, spec)
    if twin_cell is not None:
        # The same training run, finished for another table: take its result, run nothing.
        record = {**json.loads(twin_cell.read_text()), "table": plan.table.name,
                  "reused_from": str(twin_cell.parent)}
        d.mkdir(parents=True, exist_ok=True)
        (d / "cell.json").write_text(json.dumps(spec, indent=2))
        tmp = d / "eval.json.tmp"
        tmp.write_text(json.dumps(record, indent=2))
        os.replace(tmp, done)
        print(f"[{plan.table.name}] {cell.name}: same run as {twin_cell.parent}: accuracy "
              f"{100 * record['accuracy']:.2f} % (reused)", file=log)
        return record, True
    d.mkdir(parents=True, exist_ok=True)
    spec_file = d / "cell.json"
    if spec_file.is_file():
        _check_same_spec(d, spec)
    else:
        spec_file.write_text(json.dumps(spec, indent=2))
    argv = train_argv(plan, cell)
    if (d / "last.pt").is_file():
        argv.append("--resume")
    print(f"[{plan.table.name}] {cell.name}: python -m twin.train {' '.join(argv)}", file=log)
    t0 = time.perf_counter()
    rc = train.main(argv)
    if rc != 0:
        raise RunError(f"{d}: twin.train exited with status {rc}")
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = evaluate.main(evaluate_argv(plan, cell))
    if rc != 0:
        raise RunError(f"{d}: twin.evaluate exited with status {rc}")
    try:
        result = json.loads(buf.getvalue().strip().splitlines()[-1])
    except (IndexError, json.JSONDecodeError) as e:
        raise RunError(f"{d}: twin.evaluate printed no JSON result: {buf.getvalue()!r}") from e
    log_json = json.loads((d / "log.json").read_text())
    params = log_json["parameters"]
    paper_params = params["total"] if cell.k is None else round(cell.k * params["total"])
    epochs = log_json["epochs"]
    record = {**spec, **result,
              "checkpoint": plan.table.base.protocol.checkpoint,
              "active_parameters": params["active"], "total_parameters": params["total"],
              "paper_parameters": paper_params,
              "epochs": len(epochs), "batches_per_epoch": log_json["batches_per_epoch"],
              "train_seconds": epochs[-1]["elapsed_seconds"] if epochs else 0.0,
              "wall_seconds_this_call": time.perf_counter() - t0}
    tmp = d / "eval.json.tmp"
    tmp.write_text(json.dumps(record, indent=2))
    os.replace(tmp, done)
    print(f"[{plan.table.name}] {cell.name}: accuracy {100 * result['accuracy']:.2f} % "
          f"({result['correct']}/{result['n_images']}), {params['active']:,} active parameters",
          file=log)
    return record, True



def run_table(plan: Plan, log=None, skip: Optional[Dict[str, str]] = None) -> Dict[str, Any]:
    """Run every unfinished cell of the plan, then write its outputs.  ``skip``: cells not to
    run (name -> why: they failed elsewhere), reported as failed.

    Returns:
        {"ran": [cell names], "skipped": [...], "failed": {cell name: message}, "outputs": ...}.
        A failing cell stops the table; the outputs then hold the cells finished so far.
    """
    log = log or sys.stderr
    ran, skipped, failed, not_selected = [], [], {}, []
    for cell in cells(plan.table):
        if not plan.selects(cell):
            not_selected.append(cell.name)
            continue
        if skip and cell.name in skip:
            failed[cell.name] = skip[cell.name]
            continue
        try:
            _, now = run_cell(plan, cell, log=log)
        except Exception as e:  # noqa: BLE001 - report the cell, tabulate what finished
            import traceback
            traceback.print_exc(file=log)
            failed[cell.name] = f"{type(e).__name__}: {e}"
            print(f"[{plan.table.name}] {cell.name}: FAILED: {e}", file=log)
            break
        (ran if now else skipped).append(cell.name)
    outputs = write_outputs(plan)
    print(f"[{plan.table.name}] ran {len(ran)}, skipped {len(skipped)} finished cell(s)"
          + (f", {len(not_selected)} not selected" if not_selected else "")
          + f"; {outputs['markdown']}", file=log)
    return {"ran": ran, "skipped": skipped, "failed": failed, "not_selected": not_selected,
            "outputs": outputs}


def run_plans(plans, ray: Optional[str] = None, workers: Optional[int] = None, cpus_per_cell: int = 1,
              log=None) -> List[Dict[str, Any]]:
    """Run every plan (``run_table`` each, in order), or with ``ray`` (a ``--ray`` address) first
    train and evaluate their unfinished cells as Ray tasks, each distinct training run once
    (tables share cells) on a worker holding ``cpus_per_cell`` CPUs, written by that worker into
    its cell's folder (on a cluster, a filesystem every node mounts at the same path); then each
    table is tabulated as ``run_table`` does, the reused cells taken from their twins.

    Returns:
        ``run_table``'s record of each plan; on Ray the cells that failed there are in
        ``"failed"`` and not run again (the other cells of every table run to the end).
    """
    from twin import cluster

    log = log or sys.stderr
    if ray is None:
        return [run_table(plan, log=log) for plan in plans]
    jobs, specs, owners = [], [], []          # one job per distinct run; the cells it serves
    for p_i, plan in enumerate(plans):
        for cell in cells(plan.table):
            if not plan.selects(cell) or cell_state(plan, cell) == "finished":
                continue
            spec = _cell_spec(plan, cell)
            same = next((j for j, s in enumerate(specs) if _same_run(s, spec)), None)
            if same is None and find_finished_twin(plan, cell, spec) is None:
                specs.append(spec)
                jobs.append((len(jobs), plan, cell))
                owners.append([(p_i, cell.name)])
            elif same is not None:
                owners[same].append((p_i, cell.name))
    failed: Dict[int, Dict[str, str]] = {}
    print(f"experiments.run: {len(jobs)} training run(s) as Ray tasks", file=log)
    root = Path(plans[0].out).resolve() if plans else None
    from tqdm import tqdm

    bar = tqdm(total=len(jobs), desc="training runs", unit="run", dynamic_ncols=True, file=log)
    try:
        with contextlib.closing(cluster.imap(_run_cell_task, jobs, workers or 0, ray=ray, shared=root,
                                             cpus_per_worker=cpus_per_cell, lost=_lost_cell)) as results:
            for j, error in results:
                bar.update(1)
                if error is not None:
                    for p_i, name in owners[j]:
                        failed.setdefault(p_i, {})[name] = error
                    print(f"experiments.run: {jobs[j][2].name}: FAILED: {error}", file=log)
    finally:
        bar.close()
    # Each table is tabulated as run_table does (cells of other tables' runs taken as theirs),
    # its failed cells left out rather than run again here.
    return [run_table(plan, log=log, skip=failed.get(p_i, {})) for p_i, plan in enumerate(plans)]


def _lost_cell(job, why: str) -> Tuple[int, Optional[str]]:
    return job[0], why


def _run_cell_task(job) -> Tuple[int, Optional[str]]:
    """One cell's training and evaluation on a worker: ``(job number, error or None)``."""
    j, plan, cell = job
    try:
        run_cell(plan, cell)
        return j, None
    except Exception as e:  # noqa: BLE001 - reported by the caller, the other cells go on
        return j, f"{type(e).__name__}: {e}"
