"""twin.train / twin.evaluate on a handful of synthetic images (small inputs keep it fast)."""
import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from twin import evaluate, nets, train
from twin.datasets import SyntheticConfig, SyntheticSource, write_jacquard_view
from twin.nets import checkpoint

# 64 x 64 network input: the nets are fully convolutional, and 16x fewer pixels than 224.
TINY = ["--dataset", "synthetic", "--synthetic-images", "6", "--split", "0.5",
        "--batch-size", "2", "--input-size", "64", "--batches-per-epoch", "2", "--seed", "3"]


def _run(out, *extra, model="sparse-grconvnet", k="0.5"):
    args = ["--model", model, *(["--k", k] if k else []), *TINY, "--out", str(out), *extra]
    return train.main(args)


def _log(out):
    with open(Path(out) / "log.csv") as f:
        return list(csv.DictReader(f))


def test_parser_is_separate_from_main():
    args = train.build_parser().parse_args(["--model", "grconvnet", "--dataset", "cornell",
                                            "--path", "x", "--out", "y"])
    assert args.epochs == 50 and args.batch_size == 8 and args.split == 0.9


def test_tiny_run_writes_logs_and_checkpoints(tmp_path):
    out = tmp_path / "run"
    assert _run(out, "--epochs", "2") == 0
    rows = _log(out)
    assert [r["epoch"] for r in rows] == ["1", "2"]
    assert all(float(r["train_loss"]) > 0 and r["val_accuracy"] != "" for r in rows)
    # every validation image is either correct or missed for one reason
    for r in rows:
        missed = sum(int(r[f]) for f in train.VAL_MISS_FIELDS)
        assert int(r["val_correct"]) + missed == int(r["val_images"]) > 0
    log = json.loads((out / "log.json").read_text())
    assert len(log["epochs"]) == 2 and "twin.train" in log["command"]
    for name in ("best.pt", "last.pt"):
        ck = checkpoint.read(out / name)
        assert "--model sparse-grconvnet" in ck.metadata["command"]
        assert ck.metadata["data"]["dataset"] == "synthetic"
    assert checkpoint.read(out / "best.pt").storage == "compact"
    assert checkpoint.read(out / "last.pt").storage == "full"
    model = checkpoint.load(out / "best.pt", expect_name="sparse-grconvnet", expect_k=0.5)
    assert nets.is_sparse(model)


def test_resume_matches_an_uninterrupted_run(tmp_path):
    # A constant schedule: a cosine one planned over 1 epoch differs from one planned over 2.
    a, b = tmp_path / "a", tmp_path / "b"
    assert _run(a, "--epochs", "2", "--no-bf16", "--schedule", "constant") == 0
    assert _run(b, "--epochs", "1", "--no-bf16", "--schedule", "constant") == 0
    assert _run(b, "--epochs", "2", "--no-bf16", "--schedule", "constant", "--resume") == 0
    ra, rb = _log(a), _log(b)
    assert [r["epoch"] for r in rb] == ["1", "2"]
    # A setting the resumed run could not honour is refused, not recorded and ignored.
    assert _run(b, "--epochs", "3", "--no-bf16", "--schedule", "constant", "--resume", "--lr", "0.5") == 2
    assert [r["epoch"] for r in _log(b)] == ["1", "2"]
    for key in ("train_loss", "val_loss"):
        assert float(ra[-1][key]) == pytest.approx(float(rb[-1][key]), rel=1e-5)
    sa = checkpoint.read(a / "last.pt").payload
    sb = checkpoint.read(b / "last.pt").payload
    assert all(torch.allclose(sa[n].float(), sb[n].float(), atol=1e-6) for n in sa)


def test_trainer_steps_and_restore(tmp_path):
    def cfg(*extra):
        argv = ["--model", "grconvnet", *TINY, "--epochs", "1", "--no-bf16",
                "--out", str(tmp_path / "run"), *extra]
        return train.config_from_args(train.build_parser().parse_args(argv)), argv

    trainer = train.Trainer(*cfg())
    record = trainer.fit()
    # train_epoch() and validate() assemble the record: its keys are the CSV columns, in order
    assert list(record) == train.LOG_FIELDS and trainer.step == 2
    assert list(json.loads((tmp_path / "run" / "log.json").read_text())["epochs"][0]) == train.LOG_FIELDS
    again = train.Trainer(*cfg("--resume"))
    again.restore()
    assert (again.start_epoch, again.step, again.best) == (2, 2, trainer.best)
    assert again.records == trainer.records
    assert all(torch.equal(a, b) for a, b in zip(trainer.model.state_dict().values(),
                                                 again.model.state_dict().values()))
    assert again.fit() == record                            # nothing left to run: the last record


@pytest.mark.parametrize("source", ["best.pt", pytest.param("last.pt", marks=pytest.mark.slow)])
def test_init_fine_tunes_from_a_checkpoint(tmp_path, source):
    # best.pt of a sparse run is compact (scores regenerated), last.pt full
    first = tmp_path / "first"
    assert _run(first, "--epochs", "1", "--no-bf16") == 0
    start = checkpoint.load(first / source, expect_name="sparse-grconvnet", expect_k=0.5)
    tuned = tmp_path / "tuned"
    assert _run(tuned, "--epochs", "1", "--no-bf16", "--init", str(first / source)) == 0
    log = json.loads((tuned / "log.json").read_text())
    assert log["config"]["init"] == str(first / source) and "--init" in log["command"]
    assert [e["step"] for e in log["epochs"]] == [2]       # a fresh schedule: step counted from 0
    end = checkpoint.load(tuned / "last.pt", expect_name="sparse-grconvnet", expect_k=0.5)
    # it started from the checkpoint: the frozen weights are the checkpoint's, the mask moved on
    for (_, a), (_, b) in zip(nets.masked_layers(start), nets.masked_layers(end)):
        assert torch.equal(a.weight, b.weight)
    assert not all(torch.equal(a.weight_scores, b.weight_scores)
                   for (_, a), (_, b) in zip(nets.masked_layers(start), nets.masked_layers(end)))
    assert end.loss_weights == start.loss_weights == (1.0, 1.0, 1.0, 1.0)


@pytest.mark.slow       # minutes of the default run's 8: python -m pytest -m slow
def test_init_with_new_loss_weights(tmp_path):
    first = tmp_path / "first"
    assert _run(first, "--epochs", "1", "--no-bf16") == 0
    tuned = tmp_path / "tuned"
    assert _run(tuned, "--epochs", "1", "--no-bf16", "--init", str(first / "last.pt"),
                "--loss-weights", "1,1,1,4") == 0
    log = json.loads((tuned / "log.json").read_text())
    assert log["model"]["options"]["loss_weights"] == [1.0, 1.0, 1.0, 4.0]
    for name in ("last.pt", "best.pt"):
        assert checkpoint.load(tuned / name).loss_weights == (1.0, 1.0, 1.0, 4.0)


@pytest.mark.parametrize("extra,msg", [
    (["--resume"], "one of them"),
    (["--model-option", "seed=1"], "--model-option"),
])
def test_init_bad_combinations_exit_2(tmp_path, capsys, extra, msg):
    first = tmp_path / "first"
    assert _run(first, "--epochs", "1") == 0
    assert _run(tmp_path / "x", "--init", str(tmp_path / "missing.pt")) == 2
    assert "missing.pt" in capsys.readouterr().err
    assert _run(first, "--init", str(first / "last.pt"), *extra) == 2
    assert msg in capsys.readouterr().err
    # another architecture than the checkpoint's
    assert _run(tmp_path / "y", "--init", str(first / "last.pt"), model="sparse-ginnet") == 2
    assert "sparse-ginnet" in capsys.readouterr().err


def test_evaluate_prints_json(tmp_path, capsys):
    out = tmp_path / "run"
    assert _run(out, "--epochs", "1", model="grconvnet", k=None) == 0
    capsys.readouterr()
    rc = evaluate.main(["--checkpoint", str(out / "best.pt"), "--dataset", "synthetic",
                        "--json", "--overlays", str(tmp_path / "ov")])
    assert rc == 0
    res = json.loads(capsys.readouterr().out)
    assert set(res) == {"accuracy", "correct", "n_images", "misses", "tta", "sparse_layers"} and res["tta"] == "none"
    assert res["n_images"] == 3 and 0 <= res["accuracy"] <= 1  # the held-out half of 6
    assert sum(res["misses"].values()) == res["n_images"] - res["correct"]
    assert len(list((tmp_path / "ov").glob("*.png"))) == 3


@pytest.mark.parametrize("extra,msg", [
    (["--model", "sparse-grconvnet", "--k", "1.5", "--dataset", "synthetic"], "--k"),
    (["--model", "sparse-grconvnet", "--dataset", "synthetic"], "--k is required"),
    (["--model", "grconvnet", "--k", "0.1", "--dataset", "synthetic"], "dense"),
    (["--model", "grconvnet", "--dataset", "cornell", "--path", "/no/such/dir"], "not found"),
    (["--model", "grconvnet", "--dataset", "synthetic", "--resume"], "nothing|no checkpoint"),
    (["--model", "grconvnet", "--dataset", "cornell", "--path", ".", "--object-wise"], "needs --object-map"),
    (["--model", "grconvnet", "--dataset", "synthetic", "--object-map", "map.txt"], "is for --dataset cornell"),
    (["--model", "grconvnet", "--dataset", "synthetic", "--momentum", "1.5"], "--momentum must be in"),
])
def test_bad_input_exits_2(tmp_path, capsys, extra, msg):
    assert train.main([*extra, "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert any(m in err for m in msg.split("|")), err


def test_evaluate_bad_input_exits_2(tmp_path, capsys):
    assert evaluate.main(["--checkpoint", str(tmp_path / "none.pt"), "--dataset", "synthetic",
                          "--json"]) == 2
    assert "none.pt" in capsys.readouterr().err
    ck = tmp_path / "m.pt"
    checkpoint.save(nets.build("grconvnet"), ck)
    for extra, msg in ((["--split", "1.5"], "--split must be in (0, 1]"),
                       (["--input-size", "-5"], "--input-size must be >= 8"),
                       (["--batch-size", "0"], "--batch-size must be >= 1")):
        assert evaluate.main(["--checkpoint", str(ck), "--dataset", "synthetic", *extra]) == 2
        assert msg in capsys.readouterr().err
    # A bad file found while scoring (files are read lazily) is an error message, not a traceback.
    src = SyntheticSource(SyntheticConfig(n_images=2, image_size=(240, 320)), seed=1)
    for i in range(2):
        raw = src.load(i)
        write_jacquard_view(tmp_path / "data" / "obj", f"{i}_obj", raw.rgb, raw.depth, raw.rectangles)
    grasps = tmp_path / "data" / "obj" / "1_obj_grasps.txt"
    grasps.write_text(grasps.read_text() + "1;2;3;4\n")
    assert evaluate.main(["--checkpoint", str(ck), "--dataset", "twin", "--path", str(tmp_path / "data"),
                          "--all", "--json"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("twin.evaluate: error:") and "1_obj_grasps.txt" in err and "Traceback" not in err


def test_refuses_to_overwrite_a_run(tmp_path, capsys):
    out = tmp_path / "run"
    assert _run(out, "--epochs", "1", model="grconvnet", k=None) == 0
    assert _run(out, "--epochs", "1", model="grconvnet", k=None) == 2
    assert "--resume" in capsys.readouterr().err


@pytest.mark.skipif(shutil.which("torchrun") is None and
                    not (Path(sys.executable).parent / "torchrun").exists(),
                    reason="torchrun not installed")
@pytest.mark.slow
def test_same_command_runs_under_torchrun(tmp_path):
    torchrun = shutil.which("torchrun") or str(Path(sys.executable).parent / "torchrun")
    out = tmp_path / "ddp"
    cmd = [torchrun, "--standalone", "--nproc-per-node", "2", "-m", "twin.train",
           "--model", "sparse-ginnet", "--k", "0.3", *TINY, "--epochs", "1", "--out", str(out)]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    log = json.loads((out / "log.json").read_text())
    assert log["world_size"] == 2
    assert log["epochs"][0]["val_images"] == 3  # validation shared by both ranks, counted once
    assert checkpoint.load(out / "best.pt", expect_name="sparse-ginnet")


@pytest.mark.slow
def test_sparse_grconvnet_overfits_a_handful_of_images(tmp_path):
    """K = 0.5 Sparse-GRConvNet learns 4 synthetic images to >= 90 % rectangle accuracy."""
    out = tmp_path / "overfit"
    args = ["--model", "sparse-grconvnet", "--k", "0.5", "--dataset", "synthetic",
            "--synthetic-images", "4", "--split", "1", "--batch-size", "4",
            "--input-size", "112", "--batches-per-epoch", "50", "--epochs", "12",
            "--seed", "0", "--out", str(out)]
    assert train.main(args) == 0
    best = max(float(r["val_accuracy"]) for r in _log(out))
    assert best >= 0.9, _log(out)


@pytest.mark.slow
def test_the_split_travels_with_the_checkpoint(tmp_path, capsys):
    from twin.datasets import load_split, split_fingerprint

    out = tmp_path / "run"
    assert _run(out, "--epochs", "1", "--no-bf16") == 0
    split = load_split(out / "split.json")                 # the run keeps the split it used
    assert len(split.train) == len(split.test) == 3
    shipped = tmp_path / "shipped.pt"                       # a checkpoint away from its run folder
    shutil.copy(out / "best.pt", shipped)
    data = checkpoint.read(shipped).metadata["data"]
    assert data["split_fingerprint"] == split_fingerprint(split)
    assert data["split_file"] == str((out / "split.json").resolve())
    base = ["--checkpoint", str(shipped), "--dataset", "synthetic", "--json"]
    os.replace(out / "split.json", tmp_path / "kept.json")
    capsys.readouterr()
    assert evaluate.main(base) == 0                         # the same data rebuilds the same split
    assert json.loads(capsys.readouterr().out)["n_images"] == 3
    # more samples: the shuffle puts images on other sides, so the held-out figure is refused
    assert evaluate.main(base + ["--synthetic-images", "8"]) == 2
    err = capsys.readouterr().err
    assert "does not give the split" in err and "3 train / 3 held-out images then, 4 / 4 now" in err
    assert "--split-file" in err and "--all" in err
    assert evaluate.main(base + ["--synthetic-images", "8", "--all"]) == 0
    assert json.loads(capsys.readouterr().out)["n_images"] == 8
    # with the run's split file the grown dataset is scored on the original held-out images
    with pytest.warns(UserWarning, match="2 sample.s. of the dataset are on neither side"):
        assert evaluate.main(base + ["--synthetic-images", "8", "--split-file",
                                     str(tmp_path / "kept.json")]) == 0
    assert json.loads(capsys.readouterr().out)["n_images"] == 3
    assert not (out / "split.json").exists(), "evaluate must not write the checkpoint's split file"
    # fine-tuning it on the grown dataset with a fresh split says that the split moved
    assert _run(tmp_path / "tuned", "--epochs", "1", "--no-bf16", "--synthetic-images", "8",
                "--init", str(shipped)) == 0
    err = capsys.readouterr().err
    assert "warning: --init" in err and "another split" in err
    assert _run(tmp_path / "tuned2", "--epochs", "1", "--no-bf16", "--init", str(shipped)) == 0
    assert "another split" not in capsys.readouterr().err


def test_evaluate_warns_when_a_checkpoint_has_no_split_record(tmp_path, capsys):
    out = tmp_path / "run"
    assert _run(out, "--epochs", "1", "--no-bf16", model="grconvnet", k=None) == 0
    ck = checkpoint.read(out / "best.pt")
    meta = json.loads(json.dumps(ck.metadata))
    del meta["data"]["split_fingerprint"]
    meta["data"]["split_file"] = None                        # as checkpoints made before the record
    old = tmp_path / "old.pt"
    checkpoint.save(checkpoint.model_from(ck), old, metadata=meta)
    capsys.readouterr()
    assert evaluate.main(["--checkpoint", str(old), "--dataset", "synthetic", "--json"]) == 0
    assert "does not record the split" in capsys.readouterr().err
    assert evaluate.main(["--checkpoint", str(old), "--dataset", "synthetic", "--json", "--all"]) == 0
    assert "does not record" not in capsys.readouterr().err


def test_zoom_range_sets_the_augmentation_and_is_logged(tmp_path, capsys):
    from twin.datasets import AugmentConfig

    out = tmp_path / "run"
    assert _run(out, "--epochs", "1", "--augment", "--zoom-range", "0.8,1") == 0
    cfg = json.loads((out / "log.json").read_text())["config"]
    assert cfg["augment"] is True and cfg["zoom_range"] == [0.8, 1.0]
    args = train.build_parser().parse_args(["--model", "grconvnet", *TINY,
                                            "--out", str(tmp_path / "other"),
                                            "--augment", "--zoom-range", "0.8,1"])
    train_ds, val_ds, _ = train.make_datasets(train.config_from_args(args), train.Dist())
    assert train_ds.augment == AugmentConfig(zoom_range=(0.8, 1.0)) and val_ds.augment is None
    for bad, msg in ((["--augment", "--zoom-range", "1,0.8"], "'1,0.8'"),
                     (["--augment", "--zoom-range", "0,1"], "'0,1'"),
                     (["--augment", "--zoom-range", "big"], "'big'"),
                     (["--zoom-range", "0.8,1"], "off for --dataset synthetic")):
        assert _run(tmp_path / "bad", *bad) == 2
        assert msg in capsys.readouterr().err


@pytest.mark.parametrize("name", nets.MODEL_NAMES)
def test_the_nets_keep_the_size_of_a_training_window(name):
    """Fully convolutional: a 112-pixel window gives 112-pixel maps (any multiple of 4 does; the
    stem halves the input twice and the decoder doubles it back)."""
    m = nets.build(name, k=0.5 if name.startswith("sparse-") else None).train()
    for side in (112, 36):
        pred = m(torch.randn(2, 4, side, side).contiguous(memory_format=torch.channels_last))
        assert [tuple(p.shape) for p in pred] == [(2, 1, side, side)] * 4
    loss, _ = m.compute_loss(pred, torch.rand(2, 4, 36, 36))
    loss.backward()


@pytest.mark.slow       # a whole run (minutes on 2 cores): python -m pytest -m slow
def test_train_crop_trains_on_windows_and_validates_on_whole_inputs(tmp_path):
    out = tmp_path / "run"
    argv = ["--model", "sparse-grconvnet", "--k", "0.5", *TINY, "--epochs", "1", "--no-bf16",
            "--train-crop", "32", "--cache-samples", "--out", str(out)]
    trainer = train.Trainer(train.config_from_args(train.build_parser().parse_args(argv)), argv)
    assert tuple(trainer.train_ds[0]["x"].shape) == tuple(trainer.train_ds[0]["y"].shape) == (4, 32, 32)
    assert tuple(trainer.val_ds[0]["x"].shape) == (4, 64, 64) and trainer.val_ds.train_crop is None
    batch = next(iter(trainer.loader))
    assert tuple(batch["x"].shape) == (2, 4, 32, 32)
    record = trainer.fit()
    assert record["val_images"] == 3 and record["train_loss"] > 0
    log = json.loads((out / "log.json").read_text())
    assert log["config"]["train_crop"] == 32 and log["config"]["cache_samples"] is True
    assert "--train-crop 32" in checkpoint.read(out / "best.pt").metadata["command"]
    # The command line, end to end.
    assert _run(tmp_path / "cli", "--epochs", "1", "--train-crop", "32") == 0
    assert _log(tmp_path / "cli")[0]["val_images"] == "3"


def _bn_buffers(model):
    return {n: b.clone() for n, b in model.named_buffers() if "running" in n}


def test_recalibrated_batch_norm_is_the_average_of_whole_inputs_and_keeps_the_mask():
    from twin.datasets import make_dataset
    from twin.nets.layers import masked_layers

    ds = make_dataset("synthetic", None, split=None, n_images=4, out_size=64)
    model = nets.build("sparse-grconvnet", k=0.5, seed=0)
    masks = [torch.cat([m.reshape(-1) for m in layer.masks() if m is not None])
             for _, layer in masked_layers(model)]
    for bn in model.modules():
        if isinstance(bn, torch.nn.BatchNorm2d):
            bn.running_mean.fill_(5.0)                   # stale statistics, e.g. of windows
            bn.num_batches_tracked.fill_(1000)
    rng = torch.get_rng_state()
    train.recalibrate_batch_norm(model, ds, batches=2, batch_size=2, seed=0)
    assert torch.equal(rng, torch.get_rng_state())       # the training's random stream is left alone
    assert not model.training and all(not m.training for m in model.modules())
    # Two batches of two cover the four images once: the first batch norm's mean is then the
    # mean over every image of what the first convolution gives for it.
    x = torch.stack([ds[i]["x"] for i in range(len(ds))])
    with torch.no_grad():
        w, b = model.conv1.masked_weight_bias()
        first = torch.nn.functional.conv2d(x, w, b, stride=model.conv1.stride,
                                           padding=model.conv1.padding)
    assert torch.allclose(model.bn1.running_mean, first.mean(dim=(0, 2, 3)), atol=1e-5)
    assert model.bn1.momentum == 0.1
    after = [torch.cat([m.reshape(-1) for m in layer.masks() if m is not None])
             for _, layer in masked_layers(model)]
    assert all(torch.equal(a, b) for a, b in zip(masks, after))
    # Sparse-GINNet has dropout: it stays off while the batch norms gather their statistics.
    gi = nets.build("sparse-ginnet", k=0.5, seed=0).train()
    seen = []
    for m in gi.modules():
        if isinstance(m, torch.nn.modules.dropout._DropoutNd):
            m.register_forward_hook(lambda mod, i, o: seen.append(mod.training))
    train.recalibrate_batch_norm(gi, ds, batches=1, batch_size=2, seed=0)
    assert seen and not any(seen)


def test_bn_recalibrate_changes_the_saved_statistics_not_the_training(tmp_path):
    """With --train-crop the steps' running statistics are of windows; --bn-recalibrate (on by
    default there) recomputes them over whole inputs after each epoch. The steps themselves are
    the same: the running statistics do not enter a training forward pass."""
    runs = {}
    for n in ("0", "2"):
        out = tmp_path / f"bn{n}"
        assert _run(out, "--epochs", "2", "--no-bf16", "--train-crop", "32",
                    "--bn-recalibrate", n) == 0
        runs[n] = (_log(out), checkpoint.model_from(checkpoint.read(out / "last.pt")))
    (log0, m0), (log2, m2) = runs["0"], runs["2"]
    assert [r["train_loss"] for r in log0] == [r["train_loss"] for r in log2]
    assert all(torch.equal(a, b) for a, b in zip(m0.parameters(), m2.parameters()))
    b0, b2 = _bn_buffers(m0), _bn_buffers(m2)
    assert any(not torch.allclose(b0[n], b2[n]) for n in b0 if "mean" in n)
    meta = checkpoint.read(tmp_path / "bn2" / "last.pt").metadata
    assert meta["bn_recalibrated"]["batches"] == 2
    assert "bn_recalibrated" not in checkpoint.read(tmp_path / "bn0" / "last.pt").metadata
    cfg = lambda *extra: train.config_from_args(train.build_parser().parse_args(
        ["--model", "grconvnet", *TINY, "--out", str(tmp_path / "c"), *extra]))
    assert cfg("--train-crop", "32").bn_recalibrate == train.BN_RECALIBRATE_BATCHES
    assert cfg().bn_recalibrate == 0 and cfg("--bn-recalibrate", "4").bn_recalibrate == 4
    assert _run(tmp_path / "bad", "--bn-recalibrate", "-1") == 2


@pytest.mark.parametrize("extra,msg", [
    (["--train-crop", "30"], "multiple of 4"),
    (["--train-crop", "68"], "multiple of 4 in [8, --input-size 64]"),
    (["--threads", "0"], "--threads must be >= 1"),
])
def test_bad_train_crop_exits_2(tmp_path, capsys, extra, msg):
    assert _run(tmp_path / "r", "--epochs", "1", *extra) == 2
    assert msg in capsys.readouterr().err


RECIPE = """\
description: a tiny recipe
model: sparse-grconvnet
k: 0.5
dataset: synthetic
synthetic_images: 6
split: 0.5
batch_size: 2
input_size: 64
batches_per_epoch: 2
steps: 4
seed: 3
"""


def test_a_recipe_runs_its_command_and_continues_rather_than_restarts(tmp_path, capsys):
    recipe = tmp_path / "tiny.yaml"
    recipe.write_text(RECIPE + "synthetic_images_typo: 1\n")
    assert train.main(["--recipe", str(recipe), "--out", str(tmp_path / "x")]) == 2
    assert "unknown recipe key(s) synthetic_images_typo" in capsys.readouterr().err
    recipe.write_text(RECIPE)
    run = tmp_path / "run"
    assert train.main(["--recipe", str(recipe), "--out", str(run)]) == 0
    said = capsys.readouterr().out
    assert "--epochs 2" in said and "--resume" not in said
    direct = tmp_path / "direct"
    assert _run(direct, "--epochs", "2") == 0
    assert [r["train_loss"] for r in _log(run)] == [r["train_loss"] for r in _log(direct)]
    # run again: it continues the run (finished here: nothing more to do), never starts over
    assert train.main(["--recipe", str(recipe), "--out", str(run)]) == 0
    assert "--resume" in capsys.readouterr().out
    assert len(_log(run)) == 2
    # a changed recipe is not the run's recipe any more
    recipe.write_text(RECIPE.replace("seed: 3", "seed: 4"))
    assert train.main(["--recipe", str(recipe), "--out", str(run)]) == 2
    assert "seed differ" in capsys.readouterr().err


def test_a_recipe_says_what_is_inconsistent(tmp_path, capsys):
    recipe = tmp_path / "r.yaml"
    for text, said in ((RECIPE.replace("steps: 4", "steps: 5"), "not a whole number of epochs"),
                       (RECIPE + "epochs: 3\n", "not both"),
                       (RECIPE.replace("dataset: synthetic", "dataset: twin"), "needs 'data'"),
                       ("- a list\n", "a mapping")):
        recipe.write_text(text)
        assert train.main(["--recipe", str(recipe), "--out", str(tmp_path / "o")]) == 2
        assert said in capsys.readouterr().err
    assert train.main(["--recipe", str(tmp_path / "none.yaml")]) == 2
    assert "no recipe file" in capsys.readouterr().err


def test_every_shipped_recipe_reads_and_names_a_file_that_ships():
    from twin.paths import CHECKPOINTS_DIR, ROOT

    recipes = sorted((CHECKPOINTS_DIR / "recipes").glob("*.yaml"))
    assert recipes
    for path in recipes:
        r = train.load_recipe(path)
        assert (ROOT / r["ships_as"]).is_file(), path
        if r.get("init"):
            assert (ROOT / r["init"]).is_file(), path
        argv = train.recipe_argv(r, Path("/data"), Path("/tmp/unused-run"))
        args = train.build_parser().parse_args(argv)
        assert args.model == r["model"] and args.path == f"/data/{r['data']}"


def test_a_teacher_s_maps_are_extra_targets(tmp_path, capsys):
    from twin import nets

    teacher = tmp_path / "teacher.pt"
    checkpoint.save(nets.build("grconvnet", in_channels=4, seed=9), teacher)
    plain, taught, heavy = tmp_path / "plain", tmp_path / "taught", tmp_path / "heavy"
    assert _run(plain, "--epochs", "1", "--no-bf16", "--schedule", "constant") == 0
    assert _run(taught, "--epochs", "1", "--no-bf16", "--schedule", "constant", "--teacher", str(teacher)) == 0
    assert _run(heavy, "--epochs", "1", "--no-bf16", "--schedule", "constant", "--teacher", str(teacher),
                "--distill-weight", "3") == 0
    p, t, h = (_log(d)[0] for d in (plain, taught, heavy))
    assert p["train_distill"] == "" and float(t["train_distill"]) > 0
    # The same batches: the labels' part is the same, the teacher's is added with its weight.
    labels = sum(float(p[f"train_{n}"]) * w for n, w in zip(nets.MAP_NAMES, (1, 1, 1, 1)))
    assert float(p["train_loss"]) == pytest.approx(labels, rel=1e-4)
    first = float(t["train_loss"]) - float(t["train_distill"])
    assert first == pytest.approx(sum(float(t[f"train_{n}"]) for n in nets.MAP_NAMES), rel=1e-4)
    assert float(h["train_loss"]) - 3 * float(h["train_distill"]) == pytest.approx(
        sum(float(h[f"train_{n}"]) for n in nets.MAP_NAMES), rel=1e-4)
    # Bad input: a missing teacher, a weight without one, a teacher of other inputs.
    capsys.readouterr()
    assert _run(tmp_path / "x", "--teacher", str(tmp_path / "none.pt")) == 2
    assert "--teacher: checkpoint not found" in capsys.readouterr().err
    assert _run(tmp_path / "y", "--distill-weight", "2") == 2
    assert "give --teacher" in capsys.readouterr().err
    rgb_only = tmp_path / "rgb.pt"
    checkpoint.save(nets.build("grconvnet", in_channels=3), rgb_only)
    assert _run(tmp_path / "z", "--teacher", str(rgb_only)) == 2
    assert "takes 3 input channels, the student 4" in capsys.readouterr().err
