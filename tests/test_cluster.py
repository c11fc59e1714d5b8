"""The work on a Ray cluster (``twin.cluster``, ``--ray``): the same data as this machine's
processes, no task lost or written twice when a worker or the caller dies, workers set up once,
and without Ray a one-line answer saying how to install it.

The Ray tests run on a local Ray instance (``pip install -e ".[cluster]"``) and skip without Ray;
the in-process ones share one instance, started once for the file.
"""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from twin import cluster
from twin.datagen.candidates import CandidateConfig
from twin.datagen.compare import compare_runs, written_twice
from twin.datagen.generate import GenerationConfig, read_manifest, run

try:
    import ray
except ImportError:
    ray = None

needs_ray = pytest.mark.skipif(ray is None, reason='Ray is not installed (pip install -e ".[cluster]")')

#: Small, quick scenes (few candidates) of the varied pool: a few seconds each.
CONFIG = GenerationConfig(objects="varied", seed=11, candidates=CandidateConfig(antipodal=4, random=1))
DATAGEN_ARGV = ["--objects", "varied", "--seed", "11", "--antipodal", "4", "--random", "1", "--no-progress"]
N_SCENES = 5


# ------------------------------------------------------------------ without Ray
@pytest.fixture
def no_ray(monkeypatch):
    """Ray's import fails, as where the extra is not installed."""
    monkeypatch.setitem(sys.modules, "ray", None)


@pytest.mark.parametrize("command", ["datagen", "densify", "evaluate", "mounts", "experiments"])
def test_without_ray_every_ray_option_exits_2_with_one_line(command, no_ray, tmp_path, capsys):
    from experiments import run as experiments_run
    from twin import evaluate, mounts
    from twin.datagen import cli, densify

    argv = {
        "datagen": (cli.main, ["--objects", "primitives", "--scenes", "1", "--out", str(tmp_path / "d")]),
        "densify": (densify.main, ["--data", str(tmp_path / "d")]),
        "evaluate": (evaluate.main, ["--checkpoint", "x.pt", "--dataset", "twin", "--path", str(tmp_path), "--sgt"]),
        "mounts": (mounts.main, ["--out", str(tmp_path / "m")]),
        "experiments": (experiments_run.main, ["sparse-grconvnet", "--dataset", "synthetic"]),
    }[command]
    main, args = argv
    assert main(args + ["--ray", "local"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'pip install -e ".[cluster]"' in err[0], err
    assert not (tmp_path / "d").exists() and not (tmp_path / "m").exists()     # nothing was started


def test_ray_problem_names_a_bad_address():
    assert cluster.ray_problem(None) is None
    if ray is not None:
        assert cluster.ray_problem("local") is None and cluster.ray_problem("ray://10.0.0.2:10001") is None
        assert "HOST:PORT" in cluster.ray_problem("headnode")
    assert "address" in cluster.ray_problem("")


def test_the_process_backend_runs_the_initializer_once_per_worker(tmp_path):
    marks = tmp_path / "marks"
    marks.mkdir()
    out = list(cluster.imap(_pid_task, range(12), workers=2, initializer=_mark_start, initargs=(str(marks),)))
    assert sorted(v for v, _ in out) == [v * v for v in range(12)]
    starts = _starts(marks)
    # Every process that ran a task ran the initializer first, each once.  (Two are started; on a
    # busy machine the first can run all twelve tasks before the second has set up, and the pool
    # ends it at the end before its initializer has run.)
    assert 1 <= len(starts) <= 2 and set(starts.values()) == {1} and {p for _, p in out} <= set(starts)


# ------------------------------------------------------------------ on a local Ray instance
@pytest.fixture(scope="module")
def local_ray():
    if ray is None:
        pytest.skip('Ray is not installed (pip install -e ".[cluster]")')
    with cluster.session("local", 2) as rt:      # as the commands start it
        # This file's task functions travel by value: the workers cannot import a test module.
        rt.cloudpickle.register_pickle_by_value(sys.modules[__name__])
        yield rt


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The scenes made by this machine's processes: what every Ray run must equal."""
    out = tmp_path_factory.mktemp("reference") / "run"
    run(out, N_SCENES, CONFIG, workers=2, progress=False)
    return out


def _pid_task(x):
    return x * x, os.getpid()


def _mark_start(folder):
    with open(Path(folder, str(os.getpid())), "a") as f:
        f.write("started\n")


def _starts(folder: Path) -> dict[int, int]:
    """pid -> how many times that process ran the initializer."""
    return {int(p.name): len(p.read_text().splitlines()) for p in folder.iterdir()}


@needs_ray
def test_ray_workers_are_set_up_once_each_and_return_every_result(local_ray, tmp_path):
    marks = tmp_path / "marks"
    marks.mkdir()
    started = {}
    out = list(cluster.imap(_pid_task, range(40), workers=2, initializer=_mark_start, initargs=(str(marks),),
                            ray="local", shared=tmp_path, on_start=started.update))
    assert sorted(v for v, _ in out) == [v * v for v in range(40)]
    pids = {p for _, p in out}
    assert len(pids) == 2 and os.getpid() not in pids               # two actors did the work
    assert _starts(marks) == {p: 1 for p in pids}                     # each set up once, not per task
    assert started == {"workers": 2, "nodes": 1, "backend": "ray"}
    assert not list(tmp_path.glob(".cluster-probe-*"))               # the shared-folder probe is gone


@needs_ray
def test_datagen_on_ray_writes_the_same_scenes_as_two_processes(local_ray, reference, tmp_path):
    summary = run(tmp_path / "run", N_SCENES, CONFIG, workers=0, progress=False, ray="local")
    assert summary["backend"] == "ray" and summary["workers"] == 2 and summary["scenes_this_run"] == N_SCENES
    assert compare_runs(reference, tmp_path / "run") == []
    assert len(read_manifest(tmp_path / "run")) == N_SCENES
    # The equality can fail: one changed label file is found.
    grasps = next((tmp_path / "run").rglob("*_grasps.txt"))
    grasps.write_text(grasps.read_text() + "1;1;0;10;5\n")
    assert compare_runs(reference, tmp_path / "run") == [f"differs: {grasps.relative_to(tmp_path / 'run')}"]


def _ray_pids(pattern: str) -> dict[int, int]:
    """pid -> parent pid of the processes whose command line starts with ``pattern``."""
    found = {}
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            cmd = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            ppid = int((proc / "stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        if cmd.startswith(pattern):
            found[int(proc.name)] = ppid
    return found


def _wait_for_lines(manifest: Path, n: int, proc, timeout: float = 120.0) -> None:
    t0 = time.time()
    while time.time() - t0 < timeout:
        if manifest.is_file() and len(manifest.read_text().splitlines()) >= n:
            return
        if proc.poll() is not None:
            pytest.fail(f"the run ended before {n} scenes: {proc.stderr.read()}")
        time.sleep(0.2)
    pytest.fail(f"no {n} scenes in {timeout} s")


# Slow (half a minute: two datagen runs in their own processes, one killed): the default run keeps
# the in-process guarantees (a task that kills every worker is reported, workers set up once).
@pytest.mark.slow
@needs_ray
@pytest.mark.skipif(not Path("/proc").is_dir(), reason="finds Ray's workers in /proc")
def test_a_killed_worker_and_a_killed_caller_lose_no_scene_and_write_none_twice(reference, tmp_path):
    out = tmp_path / "run"
    argv = [sys.executable, "-m", "twin.datagen", *DATAGEN_ARGV, "--scenes", str(N_SCENES), "--out", str(out),
            "--ray", "local", "--workers", "2"]
    before = set(_ray_pids("ray::"))
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _wait_for_lines(out / "manifest.jsonl", 1, proc)
        workers = [p for p in _ray_pids("ray::Worker") if p not in before]
        assert workers, "no Ray worker found"
        os.kill(workers[0], signal.SIGKILL)           # a worker dies mid-run: its task is retried
        _wait_for_lines(out / "manifest.jsonl", 3, proc)
        proc.kill()                                   # then the caller dies
        proc.wait(30)
        done = len(read_manifest(out))
        assert done < N_SCENES
        # Run again with --resume: it goes on where it stopped.
        again = subprocess.run(argv + ["--resume"], capture_output=True, text=True, timeout=300)
        assert again.returncode == 0, again.stderr
        assert f"{N_SCENES - done} scenes in" in again.stdout
    finally:
        if proc.poll() is None:
            proc.kill()
        # A caller killed outright leaves Ray's node agents behind: end the ones this test made.
        for pid, ppid in _ray_pids("ray::").items():
            if pid not in before and ppid == 1:
                os.kill(pid, signal.SIGKILL)
    assert written_twice(out) == []
    assert compare_runs(reference, out) == []


@needs_ray
def test_densify_on_ray_adds_the_same_grasps(local_ray, reference, tmp_path):
    import shutil

    from twin.datagen import densify

    a, b = tmp_path / "a", tmp_path / "b"
    shutil.copytree(reference, a)
    shutil.copytree(reference, b)
    cfg = densify.DensifyConfig(seed=3, antipodal=4, random=0)
    sa = densify.run(a, cfg, workers=2, progress=False, limit=3)
    sb = densify.run(b, cfg, workers=0, progress=False, limit=3, ray="local")
    assert sa["scenes_this_run"] == sb["scenes_this_run"] == 3 and sa["added"] == sb["added"]
    for f in sorted(a.rglob("*_grasps.txt")):
        assert f.read_bytes() == (b / f.relative_to(a)).read_bytes(), f
    strip = lambda p: sorted(json.dumps({k: v for k, v in json.loads(ln).items() if k != "seconds"})  # noqa: E731
                             for ln in (p / "densify.jsonl").read_text().splitlines())
    assert strip(a) == strip(b)


@needs_ray
def test_a_folder_the_workers_cannot_see_is_refused(local_ray, tmp_path, monkeypatch):
    # Every worker reads the probe file back; here the probe is removed before they can.
    real_write = Path.write_text

    def vanish(self, text, *a, **k):
        n = real_write(self, text, *a, **k)
        if self.name.startswith(".cluster-probe-"):
            self.unlink()
        return n

    monkeypatch.setattr(Path, "write_text", vanish)
    with pytest.raises(cluster.ClusterError, match="do not see"):
        list(cluster.imap(_pid_task, range(4), workers=2, ray="local", shared=tmp_path))


@needs_ray
@pytest.mark.slow       # two sweeps of two mounts (a minute or two on 2 cores): python -m pytest -m slow
def test_the_mount_sweep_on_ray_is_the_same_attempt_by_attempt(local_ray, tmp_path):
    from twin.mounts import main
    from twin.objects import load_object_set

    objs = tmp_path / "one.yaml"
    set1 = load_object_set("set1")
    objs.write_text(open(set1.source).read().split("  - name: lego_brick")[0]
                    .replace("urdf: urdf/", f"urdf: {set1.objects[3].urdf.parent}/"))
    common = ["--mounts", "2", "--trials-per-object", "2", "--objects", str(objs), "--no-overlays"]
    assert main(common + ["--out", str(tmp_path / "seq")]) == 0
    assert main(common + ["--out", str(tmp_path / "ray"), "--ray", "local"]) == 0
    seq, on_ray = (json.loads((tmp_path / d / "mounts.json").read_text()) for d in ("seq", "ray"))
    assert seq["mounts"] == on_ray["mounts"]
    for m in seq["mounts"]:
        a, b = (json.loads((tmp_path / d / f"mount_{m}" / "trial" / "report.json").read_text())
                for d in ("seq", "ray"))
        assert len(a["attempts"]) == len(b["attempts"]) == 2
        for x, y in zip(a["attempts"], b["attempts"]):
            x, y = ({k: v for k, v in r.items() if k != "timings_ms"} for r in (x, y))
            assert x == y


# Slow (a quarter of a minute: a trial on Ray and one here); datagen and densify on Ray stay in
# the default run.
@pytest.mark.slow
@needs_ray
def test_the_simulated_grasp_trial_on_ray_gives_the_same_outcomes(local_ray, reference, tmp_path, capsys):
    from twin import evaluate
    from twin.paths import ROOT

    ck = ROOT / "checkpoints" / "sparse-grconvnet-k10.pt"      # the default: it proposes grasps
    argv = ["--checkpoint", str(ck), "--dataset", "twin", "--path", str(reference), "--all", "--dense", "--sgt",
            "--json"]
    capsys.readouterr()
    assert evaluate.main(argv) == 0
    here = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["sgt"]
    assert evaluate.main(argv + ["--ray", "local"]) == 0
    there = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["sgt"]
    assert here == there
    assert sum(v for k, v in here["outcomes"].items() if k != "no_grasp") > 0     # grasps were tried
    assert evaluate.main([a for a in argv if a != "--sgt"] + ["--ray", "local"]) == 2     # --ray is for --sgt


@needs_ray
@pytest.mark.slow       # three smoke-scale training runs (a minute or two): python -m pytest -m slow
def test_tables_on_ray_train_each_distinct_run_once(local_ray, tmp_path, capsys):
    import shutil

    from experiments import run as experiments_run
    from experiments import tables

    d = tmp_path / "configs"
    d.mkdir()
    shutil.copy(tables.CONFIG_DIR / "base.yaml", d / "base.yaml")
    (d / "mini.yaml").write_text('title: "mini"\nlayout: k_by_split\ndataset: synthetic\n'
                                 "models:\n  - {model: sparse-grconvnet, k: [0.1, 0.9]}\nsplits: [0.9]\n")
    (d / "minik.yaml").write_text('title: "minik"\nlayout: k_by_model\ndataset: synthetic\n'
                                  "models:\n  - {model: sparse-grconvnet, k: [0.1]}\nsplits: [0.9]\n")
    out = tmp_path / "runs"
    argv = ["all", "--config-dir", str(d), "--dataset", "synthetic", "--scale", "smoke", "--out", str(out),
            "--ray", "local"]
    assert experiments_run.main(argv) == 0
    err = capsys.readouterr().err
    assert "2 training run(s) as Ray tasks" in err and "(reused)" in err        # the shared cell once
    for table, cells in (("mini", ("sparse-grconvnet_k10_90-10", "sparse-grconvnet_k90_90-10")),
                         ("minik", ("sparse-grconvnet_k10_90-10",))):
        folder = out / table / "synthetic" / "smoke"
        assert (folder / "results.csv").is_file() and (folder / "table.md").is_file()
        for c in cells:
            assert json.loads((folder / c / "eval.json").read_text())["n_images"] >= 1
    assert not list((out / "minik" / "synthetic" / "smoke" / "sparse-grconvnet_k10_90-10").glob("*.pt"))
    # Run again: nothing is left to train.
    assert experiments_run.main(argv) == 0
    assert "0 training run(s) as Ray tasks" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["lab", "aws"])
def test_the_cluster_files_are_ray_launcher_files(name):
    import yaml

    from twin.paths import ROOT

    doc = yaml.safe_load((ROOT / "experiments" / "cluster" / f"{name}.yaml").read_text())
    assert {"cluster_name", "provider", "setup_commands", "head_start_ray_commands",
            "worker_start_ray_commands"} <= set(doc)
    assert any('[cluster]' in c for c in doc["setup_commands"])          # the project, with Ray, on every node
    assert any("ray start --head" in c for c in doc["head_start_ray_commands"])
    assert doc["provider"]["type"] == {"lab": "local", "aws": "aws"}[name]


def _dies_on_3(x):
    if x == 3:
        os._exit(1)         # the worker process dies, as in a crash of the physics
    return x


@needs_ray
def test_a_task_that_kills_every_worker_is_reported_not_retried_for_ever(local_ray, monkeypatch):
    monkeypatch.setattr(cluster, "TASK_RETRIES", 1)         # two tries: each worker death costs a restart
    out = list(cluster.imap(_dies_on_3, range(6), workers=2, ray="local", lost=lambda t, why: ("lost", t, why)))
    lost = [r for r in out if isinstance(r, tuple)]
    assert sorted(r for r in out if not isinstance(r, tuple)) == [0, 1, 2, 4, 5]
    assert len(lost) == 1 and lost[0][1] == 3 and f"{cluster.TASK_RETRIES + 1} tries" in lost[0][2]
    with pytest.raises(cluster.ClusterError, match="lost after"):
        list(cluster.imap(_dies_on_3, range(6), workers=2, ray="local"))


@needs_ray
def test_workers_bigger_than_every_node_are_refused_before_any_work(local_ray):
    with pytest.raises(cluster.ClusterError, match="no node of the Ray cluster has 64 CPUs"):
        list(cluster.imap(_pid_task, range(2), ray="local", cpus_per_worker=64))


def test_a_trial_report_gives_its_kernel_plan(tmp_path):
    from types import SimpleNamespace

    from twin.trial import kernel_plan_for

    plan = {"key": "k|224|cpu|AVX2|2.13.0+cpu|1|sparse", "whole": "dense", "layers": []}
    for i, doc in enumerate(({"config": {"kernel_plan": plan}}, {"kernel_plan": plan})):
        f = tmp_path / f"r{i}.json"
        f.write_text(json.dumps(doc))
        try:
            got = kernel_plan_for(SimpleNamespace(kernel_plan=f), {})
        except Exception as exc:            # the plan's own checks may want more fields
            pytest.fail(f"{doc}: {exc}")
        assert got.key == plan["key"]


def test_resume_needs_a_run_to_continue(tmp_path, capsys):
    from twin.datagen import cli

    assert cli.main(["--objects", "primitives", "--scenes", "1", "--out", str(tmp_path / "none"), "--resume"]) == 2
    assert "holds no run to continue" in capsys.readouterr().err and not (tmp_path / "none").exists()
