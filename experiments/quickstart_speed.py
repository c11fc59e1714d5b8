"""The quickstart's attempt wall time at an earlier commit and at this checkout, measured in turn.

    python -m experiments.quickstart_speed --base REV [--rounds 6] [--trials-per-object 1] [--no-bf16]
                                           [--out FILE]

Checks ``--base`` out into a git worktree beside the repository (its sparse kernel, when its C
source is this checkout's, copied from this checkout's build, so both run the same kernel), then
runs the quickstart, ``python -m twin.trial --objects set1`` with its defaults but
``--trials-per-object`` (the first attempts on each object, 1 by default; ``--no-bf16``: the
network in fp32 where the machine would pick bf16), at the base and here in turn (the base first in
odd rounds, this checkout first in even ones), ``--rounds`` times each, one run at a time: short runs in turn, so that the machine's slow
spells fall on both sides alike.  Each run's median timings, the median
wall time of all attempts of each side, and their ratio go into ``--out`` (JSON) after every run,
with the machine and both commits.  The machine's noise is of the order of 10 % between runs a
few minutes apart: take it on an idle machine, and read the ratio of the pooled medians.
Exit code 0 when every run finished, 1 when one failed, 2 on bad input.
"""
from __future__ import annotations

import argparse
import filecmp
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Optional

from experiments import avx2_only
from experiments import headline as hl

KERNEL = Path("twin") / "nets" / "_kernels"
QUICKSTART = ("-m", "twin.trial", "--objects", "set1")


def worktree(base: str, where: Path) -> Path:
    """A worktree of ``base`` in ``where``, with this checkout's built sparse kernel where the
    kernel's source is the same (an editable install builds it into the source tree)."""
    subprocess.run(["git", "worktree", "add", "--detach", str(where), base], cwd=hl.ROOT, check=True,
                   capture_output=True, text=True)
    here, there = hl.ROOT / KERNEL, where / KERNEL
    if (there / "spconv.c").exists() and filecmp.cmp(here / "spconv.c", there / "spconv.c", shallow=False):
        for built in here.glob("_spconv*.so"):
            shutil.copy2(built, there / built.name)
    return where


def run_quickstart(cwd: Path, out: Path, log: Path, trials_per_object: int, extra: tuple = ()) -> Optional[dict]:
    """The quickstart run in ``cwd`` (its ``twin`` package first on the path) into ``out``, with
    ``extra`` arguments; its report, or None where it failed (its output in ``log``)."""
    with open(log, "w") as f:
        rc = subprocess.run([sys.executable, *QUICKSTART, "--trials-per-object", str(trials_per_object),
                             *extra, "--out", str(out)], cwd=cwd, stdout=f,
                            stderr=subprocess.STDOUT).returncode
    report = out / "report.json"
    return json.loads(report.read_text()) if rc == 0 and report.exists() else None


#: The stages whose per-round ratios ``summary`` gives (``timings_ms`` keys of an attempt).
STAGES = ("capture", "perception", "planning", "execution", "wall")


def summary(runs: list[dict]) -> dict:
    """The pooled median wall time (ms) of each side's attempts and their ratio (here / base);
    and, per stage, the median over the rounds of each round's ratio of the two sides' medians
    (``paired_ratio``: a run and its partner run minutes apart, so a slow spell of the machine
    that lasts a round falls on both and cancels)."""
    walls: dict[str, list[float]] = {"base": [], "here": []}
    for r in runs:
        walls[r["side"]] += r["walls_ms"]
    med = {k: round(statistics.median(v), 1) for k, v in walls.items() if v}
    out = {"median_wall_ms": med, "attempts": {k: len(v) for k, v in walls.items()}}
    if len(med) == 2:
        out["ratio"] = round(med["here"] / med["base"], 3)
    by_round: dict[int, dict[str, dict]] = {}
    for r in runs:
        if "round" in r and "median_timings_ms" in r:
            by_round.setdefault(r["round"], {})[r["side"]] = r["median_timings_ms"]
    pairs = [p for p in by_round.values() if len(p) == 2]
    if pairs:
        out["paired_ratio"] = {s: round(statistics.median(p["here"][s] / p["base"][s] for p in pairs), 3)
                               for s in STAGES if all(s in p["here"] and s in p["base"] and p["base"][s] > 0 for p in pairs)}
        out["rounds_paired"] = len(pairs)
    return out


def main(argv: Optional[list[str]] = None) -> int:
    p = argparse.ArgumentParser(prog="python -m experiments.quickstart_speed", description=__doc__.split("\n\n")[0])
    p.add_argument("--base", required=True, help="the commit to compare with (e.g. the one before a change)")
    p.add_argument("--rounds", type=int, default=6, help="runs of each side, alternating (default 6)")
    p.add_argument("--trials-per-object", type=int, default=1, help="attempts per object in each run (default 1; "
                   "the quickstart's own is 5)")
    p.add_argument("--no-bf16", action="store_true", help="run the network in fp32 on both sides (the trial's "
                   "--no-bf16), where the machine would pick bf16")
    p.add_argument("--out", type=Path, default=hl.ROOT / "experiments" / "results" / "quickstart_speed.json")
    args = p.parse_args(argv)
    if args.rounds < 1 or args.trials_per_object < 1:
        print(f"error: --rounds and --trials-per-object must be at least 1, got {args.rounds} and "
              f"{args.trials_per_object}", file=sys.stderr)
        return 2
    rev = subprocess.run(["git", "rev-parse", "--short", args.base], cwd=hl.ROOT, capture_output=True, text=True)
    if rev.returncode != 0:
        print(f"error: --base {args.base!r} is not a commit of {hl.ROOT}", file=sys.stderr)
        return 2
    record = {"command": "python -m experiments.quickstart_speed " + " ".join(argv if argv is not None else sys.argv[1:]),
              "quickstart": "python " + " ".join(QUICKSTART) + f" --trials-per-object {args.trials_per_object}"
                            + (" --no-bf16" if args.no_bf16 else ""),
              "machine": hl.machine(),
              "network_precision": "fp32" if args.no_bf16 else hl.machine()["precision"],
              "environment": {k: os.environ[k] for k in (*avx2_only.SWITCHES, "OMP_NUM_THREADS") if k in os.environ},
              "base": rev.stdout.strip(), "here": hl.commit(args.out), "started": hl.now(), "runs": []}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    failed = 0
    with tempfile.TemporaryDirectory(prefix="quickstart_speed_") as tmp:
        tmp = Path(tmp)
        base = worktree(args.base, tmp / "base")
        try:
            for k in range(1, args.rounds + 1):
                sides = (("base", base), ("here", hl.ROOT))
                for side, cwd in (sides if k % 2 else sides[::-1]):      # base first, then here first
                    rep = run_quickstart(cwd, tmp / f"{side}{k}", tmp / f"{side}{k}.log", args.trials_per_object,
                                         ("--no-bf16",) if args.no_bf16 else ())
                    if rep is None:
                        failed += 1
                        print(f"{side} run {k} failed: {(tmp / f'{side}{k}.log').read_text()[-2000:]}", file=sys.stderr)
                        continue
                    walls = [a["timings_ms"]["wall"] for a in rep["attempts"]]
                    record["runs"].append({"side": side, "round": k, "success_rate": rep["success_rate"],
                                           "median_timings_ms": rep["median_timings_ms"], "walls_ms": walls})
                    print(f"{side} run {k}: median wall {statistics.median(walls):.0f} ms, "
                          f"success {rep['success_rate']:.1%}", flush=True)
                    record.update(summary(record["runs"]), finished=hl.now())
                    args.out.write_text(json.dumps(record, indent=1) + "\n")
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(base)], cwd=hl.ROOT, capture_output=True)
    s = summary(record["runs"])
    print(f"median attempt wall time: base {s['median_wall_ms'].get('base', '-')} ms, here "
          f"{s['median_wall_ms'].get('here', '-')} ms, ratio {s.get('ratio', '-')}; per-round ratios "
          f"(median over {s.get('rounds_paired', 0)} rounds): {s.get('paired_ratio', '-')}; {args.out}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
