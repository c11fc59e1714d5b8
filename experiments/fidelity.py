"""The twin's figures on seeds never used while tuning, with Baxter as it is and with the ideal
twin side by side, and the ablation of the Baxter profile item by item.

    python -m experiments.fidelity [--profiles baxter,ideal] [--seeds 100-104] [--only FIG[,FIG]]
                                   [--ablation] [--friction] [--out DIR] [--list] [--table-only]

Each (profile, figure, seed) is one step of ``experiments.headline``'s kind (the project's own
command lines as child processes, resumable, recorded in ``step.json`` with machine and commit)
in ``OUT/<profile>/<figure>/seed<S>/``; the table aggregates each figure over its seeds:

* ``set1``: ``twin.trial --objects set1`` (5 attempts per object) per seed;
* ``validation``: the validation pool's 101 unseen shapes, one attempt each per seed;
* ``packed``, ``pile``, ``pile_validation``: clutter removal, 2 rounds of 5 objects per seed;
* ``mounts``, ``mounts_calibration``: ``twin.mounts`` (9 mounts, set1 x 3) per seed.

A profile is a setup file: ``baxter`` is ``configs/sim.yaml`` (its default), ``ideal``
``configs/sim_ideal.yaml``; ``--ablation`` adds ``baxter-without-ITEM`` for each item of the
profile (``twin.trial --fidelity``), on each figure asked for but the sweeps; ``--friction`` the pads' friction at 0.6 and 1.4 times the
cited figures (``twin.trial --friction-scale``), on set1.  Seeds 100-104 were never run while the executive's
thresholds were set (those used seed 0, the mount sweeps seed 7): the figures they give are the
ones to trust.  ``OUT/README.md`` is the table (generated), ``OUT/summary.json`` the same as data.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Optional

from experiments import headline as hl
from experiments.headline import OUT, Command, Step

DEFAULT_OUT = hl.ROOT / "experiments" / "results" / "fidelity"
PROFILES = {"baxter": "configs/sim.yaml", "ideal": "configs/sim_ideal.yaml"}
ITEMS = ("wrench", "gripper", "contact", "arm", "camera_artefacts")
FIGURES = ("set1", "validation", "packed", "pile", "pile_validation", "mounts", "mounts_calibration")
DEFAULT_SEEDS = (100, 101, 102, 103, 104)
CLUTTER_ROUNDS = "2"
#: the issue's targets for the Baxter profile (figure -> (number, at least))
TARGETS = {"set1": [("success_rate", 0.97), ("first_close_success_rate", 0.90)],
           "validation": [("success_rate", 0.90)], "packed": [("grasp_success_rate", 0.90)],
           "pile": [("grasp_success_rate", 0.85)], "pile_validation": [("grasp_success_rate", 0.75)],
           "mounts": [("worst_mount", 0.95)], "mounts_calibration": [("worst_mount", 0.95)]}
KIND = {"set1": "isolated", "validation": "isolated", "packed": "clutter", "pile": "clutter",
        "pile_validation": "clutter", "mounts": "mounts", "mounts_calibration": "mounts"}


#: the pads' friction scales of the sensitivity run (``--friction``)
FRICTION_SCALES = ("0.6", "1.4")


def _setup_args(profile: str) -> tuple[str, ...]:
    if profile in PROFILES:
        return ("--config", PROFILES[profile])
    if profile.startswith("baxter-friction-x"):         # the sensitivity run, on configs/sim.yaml
        return ("--config", PROFILES["baxter"], "--friction-scale", profile.rsplit("x", 1)[1])
    return ("--fidelity", profile)          # baxter-without-ITEM, on configs/sim.yaml


def step(profile: str, fig: str, seed: int) -> Step:
    """One figure of one profile on one seed."""
    s = str(seed)
    setup = _setup_args(profile)

    def trial(*a: str) -> Command:
        return Command("twin.trial", (*a, *setup, "--seed", s, "--no-overlays", "--out", OUT), resume="--resume")

    def sweep(*a: str) -> Command:
        return Command("twin.mounts", (*a, "--config", PROFILES[profile], "--seed", s, "--no-overlays", "--out", OUT),
                       resume="--resume", absolute=True)

    cmd = {"set1": lambda: trial("--objects", "set1"),
           "validation": lambda: trial("--objects", "validation_pool", "--trials-per-object", "1"),
           "packed": lambda: trial("--objects", "set1", "--scene", "packed", "--rounds", CLUTTER_ROUNDS),
           "pile": lambda: trial("--objects", "set1", "--scene", "pile", "--rounds", CLUTTER_ROUNDS),
           "pile_validation": lambda: trial("--objects", "validation_pool", "--scene", "pile", "--rounds",
                                            CLUTTER_ROUNDS),
           "mounts": lambda: sweep(),
           "mounts_calibration": lambda: sweep("--error", "calibration")}[fig]()
    result = ("mounts.json",) if KIND[fig] == "mounts" else ("report.json",)
    return Step(f"{profile}/{fig}/seed{s}", f"{fig}, {profile}, seed {s}", KIND[fig], (cmd,), result, f"--seed {s}")


def plan(profiles, figures, seeds, ablation: bool, friction: bool = False) -> list[Step]:
    out = [step(p, f, s) for f in figures for p in profiles for s in seeds
           if not (KIND[f] == "mounts" and p not in PROFILES)]
    if ablation:          # on the figures asked for that a trial makes (a sweep takes a setup file)
        out += [step(f"baxter-without-{item}", f, s) for f in figures if KIND[f] != "mounts"
                for item in ITEMS for s in seeds]
    if friction:
        out += [step(f"baxter-friction-x{x}", "set1", s) for x in FRICTION_SCALES for s in seeds]
    return out


# ---------------------------------------------------------------------- aggregation
def _report(folder: Path) -> dict:
    return json.loads((folder / "report.json").read_text())


def aggregate(kind: str, folders: list[Path]) -> dict:
    """One figure's numbers over its seeds' finished folders."""
    if kind == "isolated":
        att = [a for f in folders for a in _report(f)["attempts"]]
        n = len(att)
        ok = sum(int(a["success"]) for a in att)
        first = sum(int(bool(a.get("first_close_success"))) for a in att)
        closes = [a["details"].get("closes") for a in att if a.get("details", {}).get("closes") is not None]
        outcomes: dict = {}
        for a in att:
            outcomes[a["outcome"]] = outcomes.get(a["outcome"], 0) + 1
        return {"attempts": n, "successes": ok, "success_rate": ok / n if n else None,
                "first_close_success_rate": first / n if n else None,
                "closes_per_attempt": sum(closes) / len(closes) if closes else None, "outcomes": outcomes}
    if kind == "clutter":
        reps = [_report(f) for f in folders]
        att = [a for r in reps for a in r["attempts"]]
        rounds = [rd for r in reps for rd in r.get("rounds", [])]
        n, ok = len(att), sum(int(a["success"]) for a in att)
        placed = sum(len(rd["objects"]) for rd in rounds)
        removed = sum(len(rd["removed"]) for rd in rounds)
        first = sum(int(bool(a.get("first_close_success"))) for a in att)
        return {"attempts": n, "successes": ok, "grasp_success_rate": ok / n if n else None,
                "first_close_success_rate": first / n if n else None,
                "rounds": len(rounds), "placed": placed, "cleared_alone": removed,
                "cleared": removed / placed if placed else None}
    if kind == "mounts":
        per: dict = {}
        for f in folders:
            for i, m in json.loads((f / "mounts.json").read_text()).get("mounts", {}).items():
                s, a = per.get(i, (0, 0))
                per[i] = (s + m["successes"], a + m["attempts"])
        n, ok = sum(a for _, a in per.values()), sum(s for s, _ in per.values())
        rates = [s / a for s, a in per.values() if a]
        return {"attempts": n, "successes": ok, "success_rate": ok / n if n else None,
                "worst_mount": min(rates) if rates else None,
                "per_mount": {i: list(v) for i, v in sorted(per.items(), key=lambda kv: int(kv[0]))}}
    raise ValueError(f"unknown kind {kind!r}")


def value(kind: str, nums: dict) -> str:
    p = hl.pct
    if kind == "isolated":
        return (f"{nums['successes']}/{nums['attempts']} ({p(nums['success_rate'])}), first close "
                f"{p(nums['first_close_success_rate'])}, {nums['closes_per_attempt'] or 0:.2f} closes/attempt")
    if kind == "clutter":
        return (f"{p(nums['grasp_success_rate'])} grasps ({nums['successes']}/{nums['attempts']}), "
                f"{p(nums['cleared'])} cleared alone ({nums['cleared_alone']}/{nums['placed']})")
    per = ", ".join(str(s) for s, _ in nums["per_mount"].values())
    return f"{nums['successes']}/{nums['attempts']} ({p(nums['success_rate'])}), worst mount {p(nums['worst_mount'])}; per mount {per}"


def table(out: Path, steps: list[Step], command: str) -> list[dict]:
    """Aggregate what is finished into ``OUT/README.md`` and ``OUT/summary.json``: this plan's
    steps and every other step folder already in ``OUT`` (runs of other profiles or seeds, in
    other processes)."""
    names = {s.name for s in steps} | {f"{p.parent.parent.name}/{p.parent.name}/{p.name}"
                                       for p in out.glob("*/*/seed*") if (p / hl.RECORD).is_file()}
    groups: dict = {}
    for name in sorted(names):
        profile, fig, _ = name.split("/")
        if fig in KIND:
            groups.setdefault((fig, profile), []).append(name)
    rows = []
    for (fig, profile), ss in groups.items():
        done = [out / n for n in ss if (hl.load_record(out / n) or {}).get("finished")]
        seeds = [n.rsplit("seed", 1)[1] for n in ss if out / n in done]
        row = {"figure": fig, "profile": profile, "seeds": seeds, "planned_seeds": len(ss), "kind": KIND[fig]}
        if done:
            nums = aggregate(KIND[fig], done)
            row.update(numbers=nums, value=value(KIND[fig], nums))
            if profile == "baxter":
                row["targets"] = [{"number": k, "at_least": t, "met": nums.get(k) is not None and nums[k] >= t}
                                  for k, t in TARGETS.get(fig, [])]
            recs = [hl.load_record(d) for d in done]
            row["commands"] = [c for r in recs for c in r["commands"]]
            row["machine"] = hl.machine_line(recs[0]["machine"]) if recs[0].get("machine") else ""
            row["commits"] = sorted({r.get("commit", "") for r in recs})
            row["wall_s"] = round(sum(r.get("wall_s", 0) for r in recs), 1)
        else:
            row["value"] = "not run yet"
        rows.append(row)
    lines = ["# The twin's figures on fresh seeds: Baxter as it is against the ideal twin", "",
             f"Generated by `{command}` (`python -m experiments.fidelity --table-only` rebuilds it).  Seeds "
             "100 and up were never run while the executive's thresholds were set (seed 0 for trials, 7 for the "
             "sweeps); a seed looked at while changing the executive is not used for its figures again (the "
             "seeds column says which ran).  `baxter` is `configs/sim.yaml` (twin.fidelity's Baxter "
             "profile), `ideal` `configs/sim_ideal.yaml`; `baxter-without-ITEM` is the Baxter profile with one "
             "item as in the ideal twin.", "",
             "| figure | profile | seeds | result | target (baxter) | wall |", "|---|---|---|---|---|---|"]
    for r in sorted(rows, key=lambda r: (FIGURES.index(r["figure"]), r["profile"] != "baxter", r["profile"])):
        tgt = "; ".join(f"{t['number']} >= {hl.pct(t['at_least'])}: {'met' if t['met'] else 'NOT met'}"
                        for t in r.get("targets", []))
        seeds = ",".join(r["seeds"]) + (f" (of {r['planned_seeds']})" if len(r["seeds"]) < r["planned_seeds"] else "")
        lines.append(f"| {r['figure']} | {r['profile']} | {seeds or '-'} | {hl._cell(r['value'])} | {tgt or '-'} | "
                     f"{hl.duration(r.get('wall_s'))} |")
    done_rows = [r for r in rows if "commands" in r]
    if done_rows:
        lines += ["", "Machine: " + done_rows[0]["machine"] + "; commits: "
                  + ", ".join(sorted({c for r in done_rows for c in r["commits"]})), "", "Commands, per seed:", ""]
        for r in done_rows:
            lines.append(f"* {r['figure']} / {r['profile']}: `{r['commands'][0]}`")
    out.mkdir(parents=True, exist_ok=True)
    (out / "README.md").write_text("\n".join(lines) + "\n")
    (out / "summary.json").write_text(json.dumps(rows, indent=1))
    return rows


def _seeds(text: str) -> tuple[int, ...]:
    out = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b) + 1)) if b else [int(a)]
    return tuple(out)


def main(argv: Optional[list[str]] = None) -> int:
    p = argparse.ArgumentParser(prog="python -m experiments.fidelity", description=__doc__.split("\n\n")[0])
    p.add_argument("--profiles", default="baxter,ideal")
    p.add_argument("--seeds", default="100-104")
    p.add_argument("--only", default=",".join(FIGURES), help=f"figures, of {', '.join(FIGURES)}")
    p.add_argument("--ablation", action="store_true", help="add each figure asked for (but the sweeps) with each Baxter item off in turn")
    p.add_argument("--friction", action="store_true",
                   help=f"add set1 with the pads' friction scaled by {' and '.join(FRICTION_SCALES)} (the sensitivity run)")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT)
    p.add_argument("--list", action="store_true", help="print the steps' commands and stop")
    p.add_argument("--table-only", action="store_true", help="rebuild the table from what is there")
    args = p.parse_args(argv)
    try:
        profiles = [x for x in args.profiles.split(",") if x]
        figures = [x for x in args.only.split(",") if x]
        seeds = _seeds(args.seeds)
    except ValueError:
        print(f"error: --seeds must be numbers or ranges like 100-104, got {args.seeds!r}", file=sys.stderr)
        return 2
    bad = [f for f in figures if f not in FIGURES] + [x for x in profiles if x not in PROFILES]
    if bad:
        print(f"error: unknown figures or profiles {bad}; figures: {list(FIGURES)}, profiles: {list(PROFILES)}",
              file=sys.stderr)
        return 2
    steps = plan(profiles, figures, seeds, args.ablation, args.friction)
    command = "python -m experiments.fidelity " + " ".join(argv if argv is not None else sys.argv[1:])
    if args.list:
        for s in steps:
            print(f"{s.name}: {s.commands[0].shown(hl._rel(args.out / s.name))}")
        return 0
    failed = 0
    if not args.table_only:
        for s in steps:
            try:
                failed += hl.run_step(s, args.out, command) == "failed"
            except KeyboardInterrupt:
                table(args.out, steps, command)
                return 130
            table(args.out, steps, command)
    table(args.out, steps, command)
    print((args.out / "README.md").read_text())
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
