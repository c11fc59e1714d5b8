"""What running on Ray costs: the data generator's scenes per minute on a local Ray instance
against this machine's process pool, Ray's per-task overhead, and the scaling with workers.

    python -m experiments.cluster_bench [--scenes-per-worker 80] [--workers 1,2] [--seed 70]
                                        [--out experiments/results/cluster/bench.json]

Every run of W workers makes the same W x ``--scenes-per-worker`` scenes (``--seed``; ``twin.datagen.compare`` checks that the
Ray run's files equal the pool's) into a temporary folder:

* ``pool``: ``twin.datagen --workers W`` (this machine's processes);
* ``ray``: ``twin.datagen --ray local --workers W`` (Ray started for the run, as a user's command
  starts it).

For each, scenes per minute over the whole run (what a user waits for, Ray's start included) and
over the steady part (first result to last; what a long run on a cluster sees).  The per-task
overhead is the time of a task that does nothing, through Ray's actors, less the same through
a plain loop.  Take it on an idle machine: the runs share its cores.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

from twin import cluster
from twin.datagen.compare import compare_runs
from twin.datagen.generate import GenerationConfig, machine_record, run

DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "cluster" / "bench.json"


def _noop(x):
    return x


def task_overhead(n: int = 2000, workers: int = 2) -> dict:
    """Seconds per no-op task on Ray's actors (queued as ``twin.cluster.imap`` queues them) and
    the seconds to start Ray and its workers."""
    import ray

    t0 = time.perf_counter()
    with cluster.session("local", workers):
        t_start = None
        for i, _ in enumerate(cluster.imap(_noop, range(n), workers, ray="local")):
            if i == 0:
                t_start = time.perf_counter()
        t_end = time.perf_counter()
        ray_started = ray.is_initialized()
    return {"tasks": n, "workers": workers, "seconds_per_task": (t_end - t_start) / (n - 1),
            "start_seconds": t_start - t0, "ray_was_started": ray_started}


def generation_run(backend: str, workers: int, scenes: int, seed: int, root: Path) -> dict:
    """One generation run of ``scenes`` scenes; its timings (and the folder, for the comparison)."""
    out = root / f"{backend}-{workers}"
    config = GenerationConfig(objects="varied", seed=seed)
    t0 = time.perf_counter()
    with _arrivals() as stamps:
        summary = run(out, scenes, config, workers=workers, progress=False,
                      ray="local" if backend == "ray" else None)
    wall = time.perf_counter() - t0
    records = [json.loads(ln) for ln in (out / "manifest.jsonl").read_text().splitlines()]
    steady = (stamps[-1] - stamps[0]) if len(stamps) > 1 else float("nan")
    return {"backend": backend, "workers": workers, "scenes": len(records), "wall_seconds": wall,
            "scenes_per_minute": 60 * len(records) / wall,
            "steady_scenes_per_minute": 60 * (len(stamps) - 1) / steady if steady > 0 else None,
            "mean_scene_seconds": sum(r.get("seconds", 0.0) for r in records) / max(1, len(records)),
            "folder": str(out), "summary_workers": summary["workers"]}


@contextlib.contextmanager
def _arrivals():
    """A list that gets the time each result of ``twin.cluster.imap`` reaches its caller."""
    stamps: list[float] = []
    real = cluster.imap

    def stamping(*a, **k):
        for r in real(*a, **k):
            stamps.append(time.perf_counter())
            yield r

    cluster.imap = stamping
    try:
        yield stamps
    finally:
        cluster.imap = real


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m experiments.cluster_bench", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    p.add_argument("--scenes-per-worker", type=int, default=80,
                   help="scenes of each run per worker (default 80: about 3 minutes a run here)")
    p.add_argument("--workers", default="1,2", help="worker counts to run, comma-separated (default 1,2)")
    p.add_argument("--seed", type=int, default=70)
    p.add_argument("--out", type=Path, default=DEFAULT_OUT)
    p.add_argument("--keep", action="store_true", help="keep the generated folders (printed)")
    args = p.parse_args(argv)
    problem = cluster.ray_problem("local")
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    try:
        counts = sorted({int(w) for w in args.workers.split(",")})
    except ValueError:
        print(f"error: --workers takes comma-separated numbers, got {args.workers!r}", file=sys.stderr)
        return 2
    if args.scenes_per_worker < 4 or not counts or min(counts) < 1:
        print("error: --scenes-per-worker must be >= 4 and --workers >= 1", file=sys.stderr)
        return 2
    root = Path(tempfile.mkdtemp(prefix="cluster-bench-"))
    import subprocess

    commit = subprocess.run(["git", "-C", str(Path(__file__).resolve().parent), "describe", "--always", "--dirty"],
                            capture_output=True, text=True).stdout.strip() or None
    result = {"command": "python -m experiments.cluster_bench " + " ".join(argv if argv is not None else sys.argv[1:]),
              "commit": commit,
              "time": time.strftime("%Y-%m-%d %H:%M:%S"), "machine": machine_record(), "scenes_per_worker": args.scenes_per_worker,
              "seed": args.seed, "runs": [], "same_data": {}}
    try:
        result["task_overhead"] = task_overhead(workers=max(counts))
        print(f"Ray: {1e3 * result['task_overhead']['seconds_per_task']:.2f} ms per task, "
              f"{result['task_overhead']['start_seconds']:.1f} s to start", flush=True)
        for w in counts:
            for backend in ("pool", "ray"):
                r = generation_run(backend, w, args.scenes_per_worker * w, args.seed, root)
                result["runs"].append(r)
                print(f"{backend:>4} x {w}: {r['scenes_per_minute']:.1f} scenes/min over the run, "
                      f"{r['steady_scenes_per_minute']:.1f} steady ({r['wall_seconds']:.0f} s)", flush=True)
            a, b = (Path(r["folder"]) for r in result["runs"][-2:])
            result["same_data"][str(w)] = compare_runs(a, b) == []
        result["comparison"] = _compare(result["runs"])
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=1))
        for line in _report(result):
            print(line)
        print(f"written: {args.out}")
    finally:
        if args.keep:
            print(f"folders kept in {root}")
        else:
            shutil.rmtree(root, ignore_errors=True)
    return 0


def _compare(runs: list[dict]) -> dict:
    by = {(r["backend"], r["workers"]): r for r in runs}
    out = {}
    for (backend, w), r in by.items():
        if backend != "ray" or ("pool", w) not in by:
            continue
        pool = by[("pool", w)]
        out[str(w)] = {"overhead_whole_run": 1 - r["scenes_per_minute"] / pool["scenes_per_minute"],
                       "overhead_steady": (1 - r["steady_scenes_per_minute"] / pool["steady_scenes_per_minute"])
                       if r["steady_scenes_per_minute"] and pool["steady_scenes_per_minute"] else None}
    ray_runs = sorted((r for r in runs if r["backend"] == "ray"), key=lambda r: r["workers"])
    if len(ray_runs) > 1:
        one = ray_runs[0]
        out["scaling"] = {str(r["workers"]): r["steady_scenes_per_minute"] / one["steady_scenes_per_minute"]
                          * one["workers"] for r in ray_runs}
    return out


def _report(result: dict) -> list[str]:
    lines = ["", f"{'run':>10}  {'scenes/min':>10}  {'steady':>8}  {'wall s':>7}"]
    for r in result["runs"]:
        lines.append(f"{r['backend'] + ' x ' + str(r['workers']):>10}  {r['scenes_per_minute']:>10.1f}  "
                     f"{r['steady_scenes_per_minute']:>8.1f}  {r['wall_seconds']:>7.0f}")
    for w, c in result["comparison"].items():
        if w == "scaling":
            lines.append("scaling (Ray, steady, x the 1-worker rate): "
                         + ", ".join(f"{k} workers {v:.2f}" for k, v in c.items()))
        else:
            lines.append(f"Ray's overhead with {w} worker(s): {100 * c['overhead_whole_run']:.1f} % over the run, "
                         f"{100 * c['overhead_steady']:.1f} % steady")
    lines.append(f"same data as the pool: {result['same_data']}")
    return lines


if __name__ == "__main__":
    sys.exit(main())
