"""The outputs of a table: ``results.csv`` (one row per cell), ``table.md`` laid out like the
paper's table, and ``plots/split_<TT-EE>.png`` (accuracy bars per split), all from the
``eval.json`` records of the finished cells; unfinished cells show as "—" / empty columns.
"""
from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Dict, List, Optional, Tuple

from experiments.tables.planner import Cell, Plan, cells, split_label
from experiments.tables.schema import DISPLAY

CSV_FIELDS = ["table", "dataset", "scale", "model", "k_percent", "split", "train_fraction",
              "accuracy_percent", "correct", "n_images", "active_parameters",
              "paper_parameters", "total_parameters", "epochs", "batches_per_epoch",
              "train_seconds", "run_dir"]


def collect(plan: Plan) -> List[Tuple[Cell, Optional[dict]]]:
    """Every cell of the table with its eval.json record (None where not finished)."""
    out = []
    for cell in cells(plan.table):
        f = plan.cell_dir(cell) / "eval.json"
        out.append((cell, json.loads(f.read_text()) if f.is_file() else None))
    return out



def _acc(r: Optional[dict]) -> str:
    return "—" if r is None else f"{100 * r['accuracy']:.2f}"


def _params(r: Optional[dict]) -> str:
    return "—" if r is None else f"{r['active_parameters']:,} ({r['paper_parameters']:,})"


def write_csv(plan: Plan, results, path: Path) -> None:
    """One row per cell (unfinished cells have empty result columns)."""
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CSV_FIELDS)
        w.writeheader()
        for cell, r in results:
            row = {"table": plan.table.name, "dataset": plan.dataset, "scale": plan.scale.name,
                   "model": cell.model,
                   "k_percent": "" if cell.k is None else round(cell.k * 100),
                   "split": split_label(cell.split), "train_fraction": cell.split,
                   "run_dir": str(plan.cell_dir(cell))}
            if r is not None:
                row.update(accuracy_percent=round(100 * r["accuracy"], 2), correct=r["correct"],
                           n_images=r["n_images"], active_parameters=r["active_parameters"],
                           paper_parameters=r["paper_parameters"],
                           total_parameters=r["total_parameters"], epochs=r["epochs"],
                           batches_per_epoch=r["batches_per_epoch"],
                           train_seconds=round(r["train_seconds"], 1))
            w.writerow(row)


def _md_rows(header: List[str], rows: List[List[str]]) -> List[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    return lines + ["| " + " | ".join(r) + " |" for r in rows]


def render_markdown(plan: Plan, results) -> str:
    """The table laid out like the paper's (accuracy in %, parameters active (K x base))."""
    t = plan.table
    by = {(c.model, c.k, c.split): r for c, r in results}
    splits = list(t.splits)
    if t.layout == "k_by_split":
        m = t.models[0]
        header = ["K (%)", "Parameters, active (paper)"] + [split_label(s) for s in splits]
        rows = []
        for k in m.ks:
            any_r = next((by[(m.model, k, s)] for s in splits if by[(m.model, k, s)]), None)
            rows.append([str(round(k * 100)), _params(any_r)]
                        + [_acc(by[(m.model, k, s)]) for s in splits])
    elif t.layout == "k_by_model":
        s = splits[0]
        ks = sorted({k for m in t.models for k in m.ks if k is not None})
        header = ["K (%)"]
        for m in t.models:
            header += [f"{DISPLAY[m.model]} parameters, active (paper)",
                       f"{DISPLAY[m.model]} accuracy (%)"]
        rows = []
        for k in ks:
            row = [str(round(k * 100))]
            for m in t.models:
                r = by.get((m.model, k, s))
                row += [_params(r), _acc(r)] if k in m.ks else ["", ""]
            rows.append(row)
    elif t.layout == "model_by_split":
        header = ["Split (train-test)"] + [Cell(m.model, m.ks[0], 0.5).label for m in t.models]
        rows = [[split_label(s)] + [_acc(by[(m.model, m.ks[0], s)]) for m in t.models]
                for s in splits]
        rows.append(["Parameters, active (paper)"] + [
            _params(next((by[(m.model, m.ks[0], s)] for s in splits
                          if by[(m.model, m.ks[0], s)]), None)) for m in t.models])
    else:  # base_vs_best
        s = splits[0]
        header = ["Model", "K (%)", "Parameters, active (paper)", "Accuracy (%)"]
        rows = []
        for m in t.models:
            done = [(k, by[(m.model, k, s)]) for k in m.ks if by[(m.model, k, s)]]
            if m.ks == (None,):
                r = by[(m.model, None, s)]
                rows.append([DISPLAY[m.model], "100", _params(r), _acc(r)])
                continue
            # Best accuracy; a tie goes to the smaller K (fewer parameters).
            best = max(done, key=lambda kr: (kr[1]["accuracy"], -kr[0]), default=None)
            if best is None:
                rows.append([f"best {DISPLAY[m.model]}", "—", "—", "—"])
            else:
                rows.append([f"best {DISPLAY[m.model]}", str(round(best[0] * 100)),
                             _params(best[1]), _acc(best[1])])
    n_done = sum(r is not None for _, r in results)
    sc = plan.scale
    epochs = ", ".join(f"{e} ({DISPLAY[m]} family)" for m, e in sc.epochs.items())
    lines = [f"## {t.title}", "",
             f"Dataset `{plan.dataset}`{'' if plan.path is None else f' ({plan.path})'}, "
             f"scale `{sc.name}`: epochs {epochs}; batches per epoch "
             f"{sc.batches_per_epoch or 'all'}; input {sc.input_size} px; batch "
             f"{t.base.protocol.batch_size}, {t.base.protocol.optimizer} "
             f"lr {t.base.protocol.lr:g}, seed {t.base.protocol.seed}. Top-1 rectangle metric "
             f"(IoU > {t.base.protocol.iou_threshold:g}, angle < "
             f"{t.base.protocol.angle_threshold_deg:g}°) on the test side of each split. "
             f"{n_done}/{len(results)} cells finished (— = not run).", ""]
    lines += _md_rows(header, rows)
    lines += ["", "Parameters: active (used by the forward pass, `twin.nets.count_parameters`), "
                  "in brackets the paper's K x base count."]
    if t.notes:
        lines += ["", t.notes]
    return "\n".join(lines) + "\n"


def render_plots(plan: Plan, results, folder: Path) -> List[Path]:
    """One PNG per split: accuracy (%) bar per cell of that split, coloured by model."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    colours = {"grconvnet": "#7f7f7f", "ginnet": "#bcbd22", "sparse-grconvnet": "#1f77b4",
               "sparse-ginnet": "#ff7f0e"}
    several = len(plan.table.models) > 1
    paths = []
    for s in plan.table.splits:
        row = [(c, r) for c, r in results if c.split == s]
        labels = [(c.label if several else (f"K={round(c.k * 100)} %" if c.k is not None
                                             else DISPLAY[c.model])) for c, _ in row]
        values = [0.0 if r is None else 100 * r["accuracy"] for _, r in row]
        fig, ax = plt.subplots(figsize=(max(4.0, 0.8 * len(row) + 1.5), 3.6))
        bars = ax.bar(range(len(row)), values, color=[colours[c.model] for c, _ in row])
        for b, (_, r) in zip(bars, row):
            ax.text(b.get_x() + b.get_width() / 2, b.get_height() + 1,
                    "n/a" if r is None else f"{100 * r['accuracy']:.1f}",
                    ha="center", va="bottom", fontsize=8)
        ax.set_xticks(range(len(row)))
        ax.set_xticklabels(labels, rotation=30 if several else 0, ha="right" if several else
                           "center", fontsize=8)
        ax.set_ylim(0, 105)
        ax.set_ylabel("accuracy (%)")
        ax.set_title(f"{plan.table.name}: split {split_label(s)} ({plan.dataset}, "
                     f"{plan.scale.name})", fontsize=9)
        fig.tight_layout()
        p = folder / f"split_{split_label(s)}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


def write_outputs(plan: Plan) -> Dict[str, Path]:
    """results.csv, table.md and plots/ for the finished cells of the plan."""
    results = collect(plan)
    plan.out.mkdir(parents=True, exist_ok=True)
    write_csv(plan, results, plan.out / "results.csv")
    (plan.out / "table.md").write_text(render_markdown(plan, results))
    render_plots(plan, results, plan.out / "plots")
    return {"csv": plan.out / "results.csv", "markdown": plan.out / "table.md",
            "plots": plan.out / "plots"}

