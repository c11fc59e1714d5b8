"""The paper's tables, re-run: configs, cells, training/evaluation runs and their outputs.
``python -m experiments.run`` is its command line.

- ``schema``: the locked base config ``experiments/configs/base.yaml`` (protocol: batch 8,
  Adam 1e-3, seed 0, 224 px, top-1 rectangle metric IoU > 0.25 and angle < 30°; scales: how
  many epochs and batches) and the table configs built on it (layout, dataset, models with
  their K values, splits); a table config that sets a locked key is refused.
- ``planner``: a table's cells (model, K, split), the ``Plan`` of one invocation (dataset,
  scale, output folder, filters) and each cell's ``twin.train`` / ``twin.evaluate`` command.
- ``runner``: runs a plan's cells through the project's own code, ``twin.train.main`` then
  ``twin.evaluate.main --json`` on the test side of the same split, and writes each result,
  with the parameter counts, to the cell's ``eval.json``.
- ``render``: ``results.csv``, ``table.md`` and the bar plots from the finished cells.

Layout::

    <out>/<table>/<dataset>/<scale>/
        <cell>/            cell.json, log.csv, log.json, last.pt, best.pt, eval.json
        results.csv        one row per cell
        table.md           laid out like the paper's table
        plots/split_<TT-EE>.png   accuracy bars, one plot per split

A cell with an ``eval.json`` is finished and skipped when the table is run again; one with a
``last.pt`` but no ``eval.json`` is resumed (``twin.train --resume``).
"""
from experiments.tables.planner import (Cell, Plan, cells, evaluate_argv, parse_fractions,
                                        split_label, train_argv)
from experiments.tables.render import (CSV_FIELDS, collect, render_markdown, render_plots,
                                       write_csv, write_outputs)
from experiments.tables.runner import (RunError, cell_state, find_finished_twin, run_cell,
                                       run_plans, run_table)
from experiments.tables.schema import (BASE_CONFIG, CONFIG_DIR, DATASETS, DISPLAY, LAYOUTS,
                                       METRIC, MODELS, SCALES, Base, ModelSpec, Protocol, Scale,
                                       Table, load_base, load_table, table_names)

__all__ = [
    "BASE_CONFIG", "CONFIG_DIR", "CSV_FIELDS", "DATASETS", "DISPLAY", "LAYOUTS", "METRIC",
    "MODELS", "SCALES", "Base", "Cell", "ModelSpec", "Plan", "Protocol", "RunError", "Scale",
    "Table", "cell_state", "cells", "collect", "evaluate_argv", "find_finished_twin",
    "load_base", "load_table", "parse_fractions", "render_markdown", "render_plots",
    "run_cell", "run_plans", "run_table", "split_label", "table_names", "train_argv", "write_csv",
    "write_outputs",
]
