"""experiments.run and experiments.tables: table configs built on the locked base, the paper
protocol, and a small table run end to end at smoke scale on the generated synthetic fixture
(then skipped on re-run, and resumed after an interruption)."""
import csv
import json
import shutil
import time

import pytest

from experiments import run
from experiments import tables as ptables
from twin.config import ConfigError

SHIPPED = {"sparse-grconvnet", "sparse-ginnet", "params-vs-accuracy", "base-vs-sparse",
           "base-vs-best-sparse", "jacquard"}
PAPER_K = [0.1, 0.3, 0.5, 0.7, 0.9]


def _configs(tmp_path, **tables):
    """A config folder with the shipped base.yaml and the given table YAML texts."""
    d = tmp_path / "configs"
    d.mkdir(exist_ok=True)
    shutil.copy(ptables.CONFIG_DIR / "base.yaml", d / "base.yaml")
    for name, text in tables.items():
        (d / f"{name}.yaml").write_text(text)
    return d


MINI = """title: "mini: Sparse-GRConvNet K x split"
layout: k_by_split
dataset: synthetic
models:
  - {model: sparse-grconvnet, k: [0.1, 0.9]}
splits: [0.9]
"""


def test_split_names_follow_the_paper():
    assert [ptables.split_label(s) for s in PAPER_K] == [
        "10-90", "30-70", "50-50", "70-30", "90-10"]
    assert ptables.Cell("sparse-ginnet", 0.5, 0.9).name == "sparse-ginnet_k50_90-10"
    assert ptables.Cell("grconvnet", None, 0.1).name == "grconvnet_10-90"


def test_every_shipped_table_builds_on_the_base():
    base = ptables.load_base()
    assert set(ptables.table_names()) == SHIPPED
    tables = {n: ptables.load_table(ptables.CONFIG_DIR / f"{n}.yaml", base) for n in SHIPPED}
    for model in ("sparse-grconvnet", "sparse-ginnet"):
        t = tables[model]
        assert [(m.model, list(m.ks)) for m in t.models] == [(model, PAPER_K)]
        assert list(t.splits) == PAPER_K and len(ptables.cells(t)) == 25
    assert len(ptables.cells(tables["params-vs-accuracy"])) == 10
    assert len(ptables.cells(tables["base-vs-sparse"])) == 20
    assert len(ptables.cells(tables["base-vs-best-sparse"])) == 12
    assert tables["jacquard"].dataset == "jacquard"
    assert all(t.dataset == "cornell" for n, t in tables.items() if n != "jacquard")


def test_paper_scale_is_the_paper_protocol(tmp_path):
    base = ptables.load_base()
    p = base.protocol
    assert (p.batch_size, p.optimizer, p.lr, p.input_size) == (8, "adam", 1e-3, 224)
    assert (p.top_n, p.iou_threshold, p.angle_threshold_deg) == (1, 0.25, 30.0)
    paper = base.scales["paper"]
    assert paper.epochs == {"grconvnet": 50, "ginnet": 30}
    assert paper.batches_per_epoch is None and paper.val_batches is None
    table = ptables.load_table(ptables.CONFIG_DIR / "sparse-ginnet.yaml", base)
    plan = ptables.Plan(table=table, dataset="cornell", path="/data/cornell", scale=paper,
                    out=tmp_path)
    for cell, epochs in ((ptables.Cell("sparse-ginnet", 0.5, 0.9), "30"),
                         (ptables.Cell("sparse-grconvnet", 0.1, 0.3), "50")):
        argv = ptables.train_argv(plan, cell)
        opt = {a: b for a, b in zip(argv, argv[1:]) if a.startswith("--")}
        assert opt["--epochs"] == epochs and opt["--batch-size"] == "8"
        assert opt["--optimizer"] == "adam" and float(opt["--lr"]) == 1e-3
        assert opt["--input-size"] == "224" and float(opt["--split"]) == cell.split
        assert "--batches-per-epoch" not in opt and "--val-batches" not in opt


@pytest.mark.parametrize("text, key", [
    ("batch_size: 16\n", "batch_size"),
    ("lr: 0.01\n", "lr"),
    ("epochs: 3\n", "epochs"),
    ("protocol: {seed: 1}\n", "protocol"),
])
def test_a_table_config_may_not_change_a_locked_key(tmp_path, text, key):
    d = _configs(tmp_path, bad=MINI + text)
    with pytest.raises(ConfigError) as e:
        ptables.load_table(d / "bad.yaml")
    msg = str(e.value)
    assert str(d / "bad.yaml") in msg and repr(key) in msg and "locked" in msg


def test_table_config_errors_name_the_file_and_key(tmp_path):
    d = _configs(tmp_path,
                 in_model=MINI.replace("k: [0.1, 0.9]}", "k: [0.1], lr: 0.1}"),
                 unknown=MINI + "colour: red\n",
                 bad_k=MINI.replace("[0.1, 0.9]", "[0.1, 1.5]"),
                 dense_k=MINI.replace("sparse-grconvnet, k: [0.1, 0.9]", "grconvnet, k: [0.1]"))
    for name, needle in (("in_model", "'lr'"), ("unknown", "colour"), ("bad_k", "'k'"),
                         ("dense_k", "dense")):
        with pytest.raises(ConfigError) as e:
            ptables.load_table(d / f"{name}.yaml")
        assert f"{name}.yaml" in str(e.value) and needle in str(e.value)
    assert run.main(["unknown", "--config-dir", str(d), "--dataset", "synthetic"]) == 2


def test_bad_table_name_exits_2_listing_the_tables(capsys):
    assert run.main(["table-9", "--dataset", "synthetic"]) == 2
    err = capsys.readouterr().err
    assert "table-9" in err and all(n in err for n in SHIPPED)


def test_every_layout_renders(tmp_path):
    """Markdown and plots of each shipped table from made-up results, some cells missing."""
    base = ptables.load_base()
    for name in sorted(SHIPPED):
        table = ptables.load_table(ptables.CONFIG_DIR / f"{name}.yaml", base)
        plan = ptables.Plan(table=table, dataset="synthetic", path=None,
                        scale=base.scales["smoke"], out=tmp_path / name)
        results = []
        for i, c in enumerate(ptables.cells(table)):
            total = 1_900_900 if "grconvnet" in c.model else 592_300
            k = 1.0 if c.k is None else c.k
            rec = {"accuracy": (i % 7) / 7, "correct": i % 7, "n_images": 7,
                   "active_parameters": int(k * total * 0.99), "paper_parameters": round(k * total),
                   "total_parameters": total, "epochs": 1, "batches_per_epoch": 2,
                   "train_seconds": 1.0}
            results.append((c, None if i % 5 == 4 else rec))
        md = ptables.render_markdown(plan, results)
        assert md.startswith(f"## {table.title}") and "—" in md
        pngs = ptables.render_plots(plan, results, tmp_path / name / "plots")
        assert len(pngs) == len(table.splits) and all(p.stat().st_size > 1000 for p in pngs)
        ptables.write_csv(plan, results, tmp_path / name / "results.csv")


@pytest.mark.slow
def test_smoke_table_runs_end_to_end_and_resumes(tmp_path, capsys):
    d = _configs(tmp_path, mini=MINI)
    out = tmp_path / "runs"
    argv = ["mini", "--config-dir", str(d), "--dataset", "synthetic", "--scale", "smoke",
            "--out", str(out)]
    t0 = time.perf_counter()
    assert run.main(argv) == 0
    elapsed = time.perf_counter() - t0
    assert elapsed < 120, f"smoke table took {elapsed:.0f} s"

    table_dir = out / "mini" / "synthetic" / "smoke"
    with open(table_dir / "results.csv") as f:
        rows = list(csv.DictReader(f))
    assert [(r["model"], r["k_percent"], r["split"]) for r in rows] == [
        ("sparse-grconvnet", "10", "90-10"), ("sparse-grconvnet", "90", "90-10")]
    for r in rows:
        assert 0.0 <= float(r["accuracy_percent"]) <= 100.0 and int(r["n_images"]) >= 1
        assert int(r["total_parameters"]) == 1_900_900
        assert int(r["paper_parameters"]) == round(int(r["k_percent"]) / 100 * 1_900_900)
        assert 0 < int(r["active_parameters"]) < int(r["total_parameters"])
        assert r["epochs"] == "1" and r["batches_per_epoch"] == "2"
    assert int(rows[0]["active_parameters"]) < int(rows[1]["active_parameters"])
    assert rows[0]["paper_parameters"] == "190090"

    md = (table_dir / "table.md").read_text()
    assert "| K (%) | Parameters, active (paper) | 90-10 |" in md
    assert "\n| 10 | " in md and "\n| 90 | " in md and "190,090" in md
    png = table_dir / "plots" / "split_90-10.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for cell in ("sparse-grconvnet_k10_90-10", "sparse-grconvnet_k90_90-10"):
        rec = json.loads((table_dir / cell / "eval.json").read_text())
        assert {"accuracy", "correct", "n_images", "train_argv"} <= set(rec)
        assert (table_dir / cell / "last.pt").is_file() and (table_dir / cell / "log.csv").is_file()

    # A second run finds every cell finished and trains nothing.
    stamps = {p: p.stat().st_mtime_ns for p in table_dir.glob("*/*.pt")}
    capsys.readouterr()
    assert run.main(argv) == 0
    assert "ran 0, skipped 2" in capsys.readouterr().err
    assert stamps == {p: p.stat().st_mtime_ns for p in table_dir.glob("*/*.pt")}

    # A cell interrupted after training (no eval.json) resumes: evaluated, not retrained.
    (table_dir / "sparse-grconvnet_k90_90-10" / "eval.json").unlink()
    assert run.main(argv) == 0
    assert "ran 1, skipped 1" in capsys.readouterr().err
    assert (table_dir / "sparse-grconvnet_k90_90-10" / "eval.json").is_file()
    assert stamps == {p: p.stat().st_mtime_ns for p in table_dir.glob("*/*.pt")}


MINI_K = """title: "mini: Sparse-GRConvNet parameters vs accuracy"
layout: k_by_model
dataset: synthetic
models:
  - {model: sparse-grconvnet, k: [0.1]}
splits: [0.9]
"""


@pytest.mark.slow
def test_filters_narrow_a_run_and_tables_share_finished_cells(tmp_path, capsys):
    d = _configs(tmp_path, mini=MINI, minik=MINI_K)
    out = tmp_path / "runs"
    common = ["--config-dir", str(d), "--dataset", "synthetic", "--scale", "smoke",
              "--out", str(out)]
    assert run.main(["mini", *common, "--k", "0.1"]) == 0
    err = capsys.readouterr().err
    assert "ran 1, skipped 0 finished cell(s), 1 not selected" in err
    mini = out / "mini" / "synthetic" / "smoke"
    assert (mini / "sparse-grconvnet_k10_90-10" / "eval.json").is_file()
    assert not (mini / "sparse-grconvnet_k90_90-10").exists()
    with open(mini / "results.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["accuracy_percent"] != "" for r in rows] == [True, False]

    # The other table's cell is the same training run: its result is taken, nothing trains.
    assert run.main(["minik", *common]) == 0
    err = capsys.readouterr().err
    assert "(reused)" in err and "ran 1," in err
    cell = out / "minik" / "synthetic" / "smoke" / "sparse-grconvnet_k10_90-10"
    assert not list(cell.glob("*.pt"))
    a = json.loads((mini / "sparse-grconvnet_k10_90-10" / "eval.json").read_text())
    b = json.loads((cell / "eval.json").read_text())
    assert b["accuracy"] == a["accuracy"] and b["reused_from"].endswith("sparse-grconvnet_k10_90-10")
    assert b["table"] == "minik"

    assert run.main(["mini", *common, "--k", "0.1,abc"]) == 2
    assert "--k: 'abc' is not a number or 'dense'" in capsys.readouterr().err
    assert run.main(["mini", *common, "--splits", "1.5"]) == 2
    assert "--splits: 1.5 is not a fraction" in capsys.readouterr().err
    # A finished cell made under other model defaults is another configuration: refused, named.
    spec_file = mini / "sparse-grconvnet_k10_90-10" / "cell.json"
    spec = json.loads(spec_file.read_text())
    assert spec["model_options"]["tail_gain"] == "auto"
    spec["model_options"]["tail_gain"] = 1.0
    spec_file.write_text(json.dumps(spec))
    assert run.main(["mini", *common, "--k", "0.1"]) == 1
    assert "differs in model_options" in capsys.readouterr().err
    assert run.main(["mini", *common, "--models", "sparse-gr"]) == 2
    assert "--models: unknown 'sparse-gr'" in capsys.readouterr().err
    # A model filter that selects nothing runs nothing and still tabulates.
    assert run.main(["mini", *common, "--models", "ginnet"]) == 0
    assert "ran 0, skipped 0 finished cell(s), 2 not selected" in capsys.readouterr().err


def test_bn_reestimate_recomputes_the_statistics_without_moving_the_mask():
    import torch

    from experiments.bn_reestimate import recalibrate_batch_norm
    from twin import nets
    from twin.datasets import make_dataset

    model = nets.build("sparse-grconvnet", k=0.5, in_channels=4)
    ds = make_dataset("synthetic", None, split=None, n_images=4, out_size=64)
    bns = [m for m in model.modules() if isinstance(m, torch.nn.modules.batchnorm._BatchNorm)]
    before = [m.running_var.clone() for m in bns]
    scores = [p.detach().clone() for n, p in model.named_parameters() if n.endswith("_scores")]
    out = recalibrate_batch_norm(model, ds, batches=3, batch_size=2)
    assert out is model and not model.training
    assert all(int(m.num_batches_tracked) == 3 and m.momentum == 0.1 for m in bns)
    assert all(not torch.equal(a, m.running_var) for a, m in zip(before, bns))
    after = [p for n, p in model.named_parameters() if n.endswith("_scores")]
    assert all(torch.equal(a, b) for a, b in zip(scores, after))


def test_compare_trials_counts_what_is_alike_and_names_what_is_not(tmp_path, capsys):
    from experiments import compare_trials

    def attempt(obj, outcome, motions, x=100.0, ms=1000.0):
        return {"object": obj, "outcome": outcome, "success": outcome == "success", "grasp_image": {"x": x},
                "timings_ms": {"wall": ms}, "details": {"motions": [{"motion": m} for m in motions]}}

    before = [attempt("cube", "success", ["approach", "descent", "lift"]),
              attempt("duck", "success", ["approach", "descent", "lift"]),
              attempt("jar", "slipped", ["approach", "descent", "lift"])]
    after = [attempt("cube", "success", ["approach", "descent", "lift"], ms=700.0),      # timings aside: alike
             attempt("duck", "success", ["approach", "descent", "approach", "descent", "lift"], x=100.5),
             attempt("jar", "success", ["approach", "descent", "lift"])]
    for name, attempts in (("before", before), ("after", after)):
        (tmp_path / name).mkdir()
        (tmp_path / name / "report.json").write_text(json.dumps({"attempts": attempts}))
    out = tmp_path / "cmp.json"
    rc = compare_trials.main([str(tmp_path / "before" / "report.json"), str(tmp_path / "after" / "report.json"),
                              "--out", str(out)])
    assert rc == 1                                                     # an outcome differs
    c = json.loads(out.read_text())
    assert (c["same_object"], c["same_outcome"], c["same_grasp"], c["same_motions"], c["identical"]) == (3, 2, 2, 2, 1)
    assert c["successes"] == [2, 3] and [d["attempt"] for d in c["differing"]] == [1, 2]
    assert "attempt 2: jar, slipped / success" in capsys.readouterr().out
    assert compare_trials.main([str(tmp_path / "before" / "report.json")] * 2) == 0
    (tmp_path / "bad.json").write_text("{}")
    assert compare_trials.main([str(tmp_path / "bad.json"), str(out)]) == 2


def test_quickstart_speed_pairs_each_round_s_two_runs():
    """The per-round ratio cancels a slow spell that the pooled medians keep."""
    from experiments.quickstart_speed import summary

    def run(side, k, scale):
        t = {"capture": 300.0 * scale, "perception": 200.0 * scale, "planning": 50.0 * scale,
             "execution": (800.0 if side == "base" else 600.0) * scale}
        t["wall"] = sum(t.values())
        return {"side": side, "round": k, "median_timings_ms": t, "walls_ms": [t["wall"]] * 3}

    # round 2 ran on a machine twice as slow: both of its runs alike
    runs = [run("base", 1, 1.0), run("here", 1, 1.0), run("here", 2, 2.0), run("base", 2, 2.0),
            run("base", 3, 1.0), run("here", 3, 1.0)]
    s = summary(runs)
    assert s["rounds_paired"] == 3
    assert s["paired_ratio"]["execution"] == 0.75
    assert s["paired_ratio"]["capture"] == 1.0
    assert s["paired_ratio"]["wall"] == round(1150 / 1350, 3)
    assert s["median_wall_ms"] == {"base": 1350.0, "here": 1150.0}
    # a round with one side only is not paired
    assert summary(runs[:3])["rounds_paired"] == 1
