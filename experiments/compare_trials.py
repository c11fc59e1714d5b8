"""Two trial reports of the same command compared attempt by attempt, timings aside.

    python -m experiments.compare_trials BEFORE/report.json AFTER/report.json [--out FILE]

For each pair of attempts (in order): the same object, the same outcome, the same chosen grasp
(its image rectangle), the same motions in the same order, and the whole record the same
(``timings_ms`` left out).  Prints the counts and every attempt whose object, outcome or motions
differ; ``--out`` writes them as JSON.  Exit code 0 when both reports have the same attempts
with the same outcomes, 1 when an outcome or the number of attempts differs, 2 on bad input.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Optional


def _record(attempt: dict) -> dict:
    return {k: v for k, v in attempt.items() if k != "timings_ms"}


def _motions(attempt: dict) -> list[str]:
    return [m["motion"] for m in attempt.get("details", {}).get("motions", [])]


def compare(before: list[dict], after: list[dict]) -> dict:
    """The counts of attempts alike in each respect, and the pairs whose object, outcome or motions differ."""
    pairs = list(zip(before, after))
    differing = [{"attempt": i, "object": (a["object"], b["object"]), "outcome": (a["outcome"], b["outcome"]),
                  "motions": (_motions(a), _motions(b))}
                 for i, (a, b) in enumerate(pairs)
                 if a["object"] != b["object"] or a["outcome"] != b["outcome"] or _motions(a) != _motions(b)]
    return {"attempts": [len(before), len(after)],
            "same_object": sum(a["object"] == b["object"] for a, b in pairs),
            "same_outcome": sum(a["outcome"] == b["outcome"] for a, b in pairs),
            "same_grasp": sum(a.get("grasp_image") == b.get("grasp_image") for a, b in pairs),
            "same_motions": sum(_motions(a) == _motions(b) for a, b in pairs),
            "identical": sum(_record(a) == _record(b) for a, b in pairs),
            "successes": [sum(bool(a["success"]) for a in before), sum(bool(b["success"]) for b in after)],
            "differing": differing}


def load_attempts(path: Path) -> list[dict]:
    try:
        report = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise SystemExit(f"{path}: not a readable trial report ({exc})")
    if not isinstance(report, dict) or not isinstance(report.get("attempts"), list):
        raise SystemExit(f"{path}: not a trial report (no 'attempts' list)")
    return report["attempts"]


def main(argv: Optional[list[str]] = None) -> int:
    p = argparse.ArgumentParser(prog="python -m experiments.compare_trials", description=__doc__.split("\n\n")[0])
    p.add_argument("before", type=Path, help="the first trial's report.json")
    p.add_argument("after", type=Path, help="the second trial's report.json")
    p.add_argument("--out", type=Path, default=None, help="write the comparison here (JSON)")
    args = p.parse_args(argv)
    try:
        before, after = load_attempts(args.before), load_attempts(args.after)
    except SystemExit as exc:
        print(exc, file=sys.stderr)
        return 2
    c = compare(before, after)
    c.update(before=str(args.before), after=str(args.after))
    n = min(len(before), len(after))
    print(f"{c['attempts'][0]} and {c['attempts'][1]} attempts, successes {c['successes'][0]} and "
          f"{c['successes'][1]}; of {n} pairs: the same object {c['same_object']}, outcome {c['same_outcome']}, "
          f"chosen grasp {c['same_grasp']}, motions {c['same_motions']}, whole record {c['identical']}")
    for d in c["differing"]:
        print(f"  attempt {d['attempt']}: {' / '.join(dict.fromkeys(d['object']))}, "
              f"{' / '.join(dict.fromkeys(d['outcome']))}; motions {len(d['motions'][0])} / {len(d['motions'][1])}")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(c, indent=2) + "\n")
    return 0 if len(before) == len(after) and c["same_outcome"] == n else 1


if __name__ == "__main__":
    sys.exit(main())
