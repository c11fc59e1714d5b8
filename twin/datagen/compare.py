"""Are two generation runs the same data?  ``python -m twin.datagen.compare DIR_A DIR_B``

The equality a run made on a Ray cluster is held to against one made on this machine's processes
(and a resumed run against an uninterrupted one), for the same settings and seed:

* the same files, each byte for byte the same: every scene's images, depth, mask, grasps and
  meta file, and ``run.json``;
* the same manifest records, scene by scene, in any order and less their ``"seconds"`` (how long
  the scene took on its worker);
* ``runs.jsonl`` (one line per invocation: timings, the machine) is not compared.

Exit status 0 when they are the same, 1 when they differ (each difference printed), 2 on bad input.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from twin.datagen.generate import read_manifest

__all__ = ["NOT_COMPARED", "TIMING_KEYS", "compare_runs", "written_twice", "main"]

#: Files of a run folder that describe the invocations, not the data.
NOT_COMPARED = ("runs.jsonl", "manifest.jsonl")
#: Manifest keys that measure the worker, not the scene.
TIMING_KEYS = ("seconds",)


def _files(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")
            if p.is_file() and p.name not in NOT_COMPARED and ".tmp" not in p.relative_to(root).parts}


def compare_runs(a: str | Path, b: str | Path, limit: int = 20) -> list[str]:
    """The differences between run folders ``a`` and ``b`` (empty: the same data), at most
    ``limit`` of each kind."""
    a, b = Path(a), Path(b)
    for d in (a, b):
        if not (d / "run.json").is_file():
            raise FileNotFoundError(f"{d}: not a twin.datagen run folder (no run.json)")
    out = []
    fa, fb = _files(a), _files(b)
    out += [f"only in {a}: {f}" for f in sorted(fa - fb)[:limit]]
    out += [f"only in {b}: {f}" for f in sorted(fb - fa)[:limit]]
    differ = [f for f in sorted(fa & fb) if (a / f).read_bytes() != (b / f).read_bytes()]
    out += [f"differs: {f}" for f in differ[:limit]]
    ma, mb = read_manifest(a), read_manifest(b)
    out += [f"manifest: scene {i} only in {a}" for i in sorted(set(ma) - set(mb))[:limit]]
    out += [f"manifest: scene {i} only in {b}" for i in sorted(set(mb) - set(ma))[:limit]]
    strip = lambda r: {k: v for k, v in r.items() if k not in TIMING_KEYS}  # noqa: E731
    out += [f"manifest: scene {i} differs: {strip(ma[i])} vs {strip(mb[i])}"
            for i in sorted(set(ma) & set(mb)) if strip(ma[i]) != strip(mb[i])][:limit]
    for d in (a, b):
        twice = written_twice(d)
        if twice:
            out.append(f"{d}/manifest.jsonl: scene(s) {twice[:limit]} finished more than once")
    return out


def written_twice(run_dir: Path) -> list[int]:
    """Scenes whose manifest has more than one finished record (a retried scene that had
    failed with an error, as a resumed run retries it, does not count)."""
    seen: dict[int, int] = {}
    for line in (Path(run_dir) / "manifest.jsonl").read_text().splitlines():
        try:
            r = json.loads(line)
        except json.JSONDecodeError:
            continue
        if r.get("status") != "error":
            seen[int(r["scene"])] = seen.get(int(r["scene"]), 0) + 1
    return sorted(i for i, n in seen.items() if n > 1)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m twin.datagen.compare", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    p.add_argument("a", type=Path)
    p.add_argument("b", type=Path)
    args = p.parse_args(argv)
    try:
        diffs = compare_runs(args.a, args.b)
    except FileNotFoundError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for d in diffs:
        print(d)
    n = len(read_manifest(args.a))
    print(f"{args.a} and {args.b}: " + ("the same data" if not diffs else f"{len(diffs)} difference(s)")
          + f" ({n} scenes)")
    return 1 if diffs else 0


if __name__ == "__main__":
    sys.exit(main())
