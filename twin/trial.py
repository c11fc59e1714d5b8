"""The trial runner: repeated grasp attempts on an object set, with a report.

    python -m twin.trial --objects set1 [--trials-per-object N] [--model default|PATH]
                         [--config FILE] [--seed S] [--gui] [--out DIR] [--resume]
    python -m twin.trial --objects set1 --scene packed|pile [--objects-per-round N] [--rounds R] ...

In the twin each attempt places one object anew at a random pose on the table (from a generator
seeded by ``--seed``, the object and the trial number, so a resumed run places the same way),
runs the grasp executive and judges success: the gripper still holds the object after the
lift, and after a shake (sideways moves of 2 cm, as the data generator's labels were made;
``executive.shake_amplitude``, ``shake_moves``) and a 1 s hold the object's pose says it is at
least 10 cm above its rest height and between the fingers.  An object lost during the lift, the
shake or the hold is ``slipped``, the message saying when.  With a real-robot config the operator
places the objects and success is judged from the gripper (after the same shake and hold);
``--operator emulator`` lets the twin emulating Baxter (``python -m twin.emulate``) play the
operator, so a trial over the wire runs unattended: each object is placed through the emulator's
``/twin/emulator/place`` topic at the pose the twin's own trial draws for that attempt (the same
``--seed``), and the "is it held?" question is answered from the emulator's ground truth
(``/twin/emulator/held``: the object both fingers hold off the table).  The
report gives, overall and per object, the ``success_rate``, the ``first_close_success_rate``
(attempts that succeeded on their first close of the gripper: no earlier pass, a fresh look or
another candidate, had closed it) and the ``closes_per_attempt`` (mean).

``--scene packed`` or ``pile`` runs clutter removal instead (``--scene isolated``, the default, is
the trial above): each round lays out N distinct objects of the set at once (``twin.sim.clutter``:
upright and packed close together, or dropped into a pile from a box), drawn with their layout
from a generator seeded by ``--seed`` and the round.  The executive grasps, lifts, carries the
object off the table and drops it beside it, until the table is clear, after two failures in a
row, or after N + 2 attempts.  Success: exactly one object came up and is between the fingers;
the twin takes whatever left the table out of the world.  The report adds the grasp success
rate and the share of the objects cleared (carried off alone: an attempt lifted exactly that one
object, which then left the table), per round and overall; objects carried off together with
another in one attempt are ``carried_off_together``, not cleared.  ``--resume``
continues at the first round not finished; a round that was interrupted is rebuilt from its seed
and rerun from its start (its attempts so far are dropped).

Writes as it goes, into ``--out``: ``report.json``, ``attempts.csv``, ``overlays/*.png`` (the
frame with the chosen rectangle and the Q map) and, at the end, ``summary.png``.
Exit codes: 0 the run completed; 2 bad input (missing checkpoint, unknown object set,
malformed config, an unknown scene, more objects per round than the set has or the table fits).
"""
from __future__ import annotations

import argparse
import csv
import datetime as dt
import json
import math
import os
import statistics
import sys
import time
import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from twin import paths
from twin.config import ConfigError, SetupConfig
from twin.fidelity import Fidelity, FidelityError
from twin.perception.preprocess import CropBox
from twin.perception.detector import GraspDetector
from twin.drivers import DriverError, create_driver, driver_class
from twin.ros import RosError
from twin.executive import (REPORTED_TIMINGS, AttemptResult, ExecutiveConfig, GraspExecutive, GripperJudge,
                             SuccessJudge, TouchNote, csv_columns, csv_row)
from twin.outcomes import OUTCOMES
from twin.nets.checkpoint import CheckpointError
from twin.nets.sparse_kernel import KernelPlan
from twin.nets.tta import TTA_MODES
from twin.objects import ObjectSet, ObjectSpec, load_object_set
from twin.perception.crop import workspace_crop
from twin.sim import clutter
from twin.sim.stage import (AttemptEffect, ClutterStage, TwinJudge, TwinStage,  # noqa: F401 (TwinJudge,
                            attempt_rng, round_rng)                              # attempt_rng: re-exported)
from twin.sim.world import World

DEFAULT_MODEL = paths.CHECKPOINTS_DIR / "sparse-grconvnet-k10.pt"
MODELS = {"default": DEFAULT_MODEL, "sparse-grconvnet": DEFAULT_MODEL,
          "sparse-ginnet": paths.CHECKPOINTS_DIR / "sparse-ginnet-k50.pt"}
CSV_FIELDS = csv_columns()
#: The attempts CSV of a clutter trial: the round, the isolated trial's columns, what came up and
#: what left the table (names separated by spaces).
CLUTTER_CSV_FIELDS = ["round", *CSV_FIELDS, "held", "removed"]

#: ``--scene``: one object at a time, or a clutter round (``twin.sim.clutter``).
SCENES = ("isolated", *clutter.SCENES)
DEFAULT_TRIALS_PER_OBJECT = 5
DEFAULT_OBJECTS_PER_ROUND = 5
DEFAULT_ROUNDS = 10
#: A clutter round ends after this many failed attempts in a row.
MAX_FAILURES_IN_A_ROW = 2
#: A clutter attempt's ``object`` when it chose no grasp (so went for no object).
NO_TARGET = "none"
#: m: where clutter attempts drop what they carried off, beside the table's side of the
#: grasping arm (the right: -y), 28 cm above the table top; near the arm's neutral pose.
DROP_OFF_BEYOND_TABLE = 0.15
DROP_OFF_X = 0.60
DROP_OFF_ABOVE_TABLE = 0.28


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m twin.trial", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--objects", default="set1", help="object set name or YAML path (default set1)")
    p.add_argument("--trials-per-object", type=int, default=None,
                   help=f"attempts per object, --scene isolated (default {DEFAULT_TRIALS_PER_OBJECT})")
    p.add_argument("--scene", default="isolated",
                   help=f"{', '.join(SCENES)}: one object per attempt (default), or clutter-removal rounds of "
                        "objects packed close together or dropped in a pile")
    p.add_argument("--objects-per-round", type=int, default=None,
                   help=f"objects laid out per clutter round, all different (default {DEFAULT_OBJECTS_PER_ROUND})")
    p.add_argument("--rounds", type=int, default=None, help=f"clutter rounds (default {DEFAULT_ROUNDS})")
    p.add_argument("--model", default="default",
                   help="'default' (Sparse-GRConvNet K=10%%), 'sparse-ginnet', or a checkpoint path")
    p.add_argument("--config", default=None, help="setup file (default configs/sim.yaml)")
    p.add_argument("--seed", type=int, default=0, help="seed of object placement and sensor noise")
    p.add_argument("--gui", action="store_true", help="show the twin in the PyBullet GUI")
    p.add_argument("--out", type=Path, default=Path("trial_out"), help="output folder (default trial_out)")
    p.add_argument("--resume", action="store_true", help="finish an interrupted run in --out")
    p.add_argument("--no-bf16", action="store_true", help="run the network in fp32")
    p.add_argument("--dense", action="store_true",
                   help="run a sparse model on the dense kernels (default: the sparse kernel where faster)")
    p.add_argument("--tta", choices=list(TTA_MODES), default=None,
                   help="average the network's maps over rotated / mirrored copies of each frame "
                        "(twin.nets.tta; default: what the checkpoint records, the shipped "
                        "Sparse-GINNet rot4, Sparse-GRConvNet none)")
    p.add_argument("--no-overlays", action="store_true", help="do not write an overlay PNG per attempt")
    p.add_argument("--fidelity", default=None, metavar="PROFILE",
                   help="the twin's fidelity profile instead of the setup file's: baxter (Baxter as it is), "
                        "ideal (the exact twin), or baxter-without-ITEM (one item off: wrench, gripper, "
                        "contact, arm, camera_artefacts), for an ablation")
    p.add_argument("--friction-scale", type=float, default=None, metavar="S",
                   help="scale the finger pads' friction per material by S (the fidelity profile's contact "
                        "model; a sensitivity run: e.g. 0.6 and 1.4)")
    p.add_argument("--speed-scale", type=float, default=None, metavar="S",
                   help="run slower than the setup file's driver.speed_scale (never faster): e.g. 0.15 for "
                        "the first supervised attempt on the real robot")
    p.add_argument("--attempts", type=int, default=None, metavar="N",
                   help="stop after N attempts of this run (isolated trials), e.g. 1 for a supervised first "
                        "attempt; --resume goes on from there")
    p.add_argument("--operator", choices=("person", "emulator"), default="person",
                   help="a robot driver's config: who places the objects and says whether one is held; "
                        "person (default: asked at the terminal) or emulator (twin.emulate does it over its "
                        "topics: an unattended trial against the emulated Baxter; isolated trials only)")
    p.add_argument("--kernel-plan", type=Path, default=None,
                   help="a JSON kernel plan, or a trial's report.json (its plan), to run instead of this machine's own; "
                        "--resume always reuses the report's")
    return p


def kernel_plan_for(args, previous: dict):
    """The kernel plan the trial runs: the resumed report's, ``--kernel-plan``'s, else this
    machine's for the model ("machine": measured once, then reused), so that the numbers, and
    with them the grasps, do not depend on how busy the machine was at start-up."""
    if previous.get("kernel_plan"):
        try:
            return KernelPlan.from_dict(previous["kernel_plan"], "the resumed report's kernel_plan")
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
    if args.kernel_plan is None:
        return "machine"
    try:
        data = json.loads(args.kernel_plan.read_text())
        if isinstance(data, dict):      # a plan, {"kernel_plan": plan}, or a trial's report.json
            data = data.get("kernel_plan") or (data.get("config") or {}).get("kernel_plan") or data
        return KernelPlan.from_dict(data, str(args.kernel_plan))
    except OSError as exc:
        raise ConfigError(f"--kernel-plan {args.kernel_plan}: {exc.strerror}") from None
    except (json.JSONDecodeError, ValueError) as exc:
        raise ConfigError(f"--kernel-plan {args.kernel_plan}: not a kernel plan ({exc})") from None


def resolve_model(model: str) -> Path:
    """Map ``--model`` to a checkpoint file; raises ``ConfigError`` if it does not exist."""
    path = MODELS.get(model, Path(model))
    if not Path(path).is_file():
        raise ConfigError(f"checkpoint {path} not found (--model {model!r}); give 'default', 'sparse-ginnet' "
                          "or the path of a checkpoint written by python -m twin.train")
    return Path(path)


def draw_overlay(result, path: Path):
    """The frame with every detected rectangle (chosen one thick, green) and the Q map beside it."""
    frame, det = result.frame, result.detection
    if frame is None:
        return
    img = frame.rgb[..., ::-1].copy()
    if det is not None:
        b = det.box
        cv2.rectangle(img, (b.x0, b.y0), (b.x0 + b.side, b.y0 + b.side), (200, 200, 200), 1)
        chosen = None if result.grasp_image is None else result.grasp_image.index
        for i, r in enumerate(det.grasps):
            pts = np.round(r.corners).astype(np.int32)
            colour, thick = ((0, 220, 0), 2) if i == chosen else ((0, 140, 255), 1)
            cv2.polylines(img, [pts], True, colour, thick, cv2.LINE_AA)
            cv2.line(img, tuple(pts[0]), tuple(pts[1]), (0, 0, 255) if i == chosen else colour, thick)
        q = np.clip(det.maps[0], 0, 1)
        qimg = cv2.applyColorMap((255 * q).astype(np.uint8), cv2.COLORMAP_JET)
        qimg = cv2.resize(qimg, (img.shape[0], img.shape[0]), interpolation=cv2.INTER_NEAREST)
        img = np.hstack([img, qimg])
    label = result.outcome.value
    cv2.putText(img, label, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(img, label, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (255, 255, 255), 1, cv2.LINE_AA)
    cv2.imwrite(str(path), img)


def close_figures(attempts: list[dict]) -> dict:
    """``first_close_success_rate`` (the attempts that succeeded on their first close of the
    gripper / the attempts) and ``closes_per_attempt`` (the gripper's closes per attempt, mean)
    of ``attempts``, over those that record them (``AttemptResult.to_dict``; a report written
    before closes were counted has none); 0.0 where none does."""
    known = [a for a in attempts if "first_close_success" in a and "closes" in a.get("details", {})]
    n = len(known)
    return {"first_close_success_rate": sum(int(a["first_close_success"]) for a in known) / n if n else 0.0,
            "closes_per_attempt": sum(a["details"]["closes"] for a in known) / n if n else 0.0}


def summarise(attempts: list[dict]) -> dict:
    """Per-object counts and close figures (``close_figures``), the overall success rate, close
    figures and timing medians."""
    per, mine = {}, {}
    for a in attempts:
        o = per.setdefault(a["object"], {"attempts": 0, "successes": 0, "outcomes": {}})
        o["attempts"] += 1
        o["successes"] += int(a["success"])
        o["outcomes"][a["outcome"]] = o["outcomes"].get(a["outcome"], 0) + 1
        mine.setdefault(a["object"], []).append(a)
    for name, o in per.items():
        o.update(close_figures(mine[name]))
    n = len(attempts)
    rate = sum(int(a["success"]) for a in attempts) / n if n else 0.0
    med = {}
    for k in REPORTED_TIMINGS:
        vals = [a["timings_ms"][k] for a in attempts if a["timings_ms"].get(k) is not None]
        if vals:
            med[k] = round(statistics.median(vals), 1)
    outcomes = {o: sum(1 for a in attempts if a["outcome"] == o) for o in OUTCOMES}
    out = {"success_rate": rate, **close_figures(attempts), "per_object": per, "outcomes": outcomes,
           "median_timings_ms": med}
    clear = [a["camera_clearance_mm"] for a in attempts if a.get("camera_clearance_mm") is not None]
    if clear:
        out["min_camera_clearance_mm"] = min(clear)
    touched = [a for a in attempts if a.get("details", {}).get("touches")]
    if touched:
        out["touches"] = touch_summary(touched)
    return out


def touch_summary(touched: list[dict]) -> dict:
    """What the descents stopped by a finger's touch said (``AttemptDetails.touches``): how many,
    how many were re-aimed and succeeded, and, where the closing directions of the touches
    that led to a grasp span the table, the offset (mm, base x and y) of the objects from where
    the camera showed them, by least squares over each touch's error along its direction.  A consistent offset of
    several millimetres is the hand-eye calibration's."""
    notes = [TouchNote.from_dict(t) for a in touched for t in a["details"]["touches"]]
    out = {"attempts": len(touched), "touches": len(notes),
           "re_aimed": sum(1 for t in notes if t.re_aimed),
           "succeeded": sum(1 for a in touched if a["success"])}
    # Only the touches whose re-aim led to a grasp: those were the object's own edge, seen off
    # by the camera pose (a neighbour's, in clutter, says nothing of it).
    seen = [n for n in (TouchNote.from_dict(t) for a in touched if a["success"] for t in a["details"]["touches"])
            if n.error is not None and n.axis is not None and n.re_aimed]
    if len(seen) >= 3:
        A = np.array([[math.cos(t.axis), math.sin(t.axis)] for t in seen])
        e = np.array([1e3 * t.error for t in seen])
        if np.linalg.svd(A, compute_uv=False)[-1] > 0.3 * math.sqrt(len(seen)):
            xy = np.linalg.lstsq(A, e, rcond=None)[0]
            out["object_offset_mm"] = [round(float(v), 1) for v in xy]
            out["offset_rms_mm"] = round(float(np.sqrt(np.mean((A @ xy - e) ** 2))), 1)
    return out


def attempt(executive: GraspExecutive, judge: SuccessJudge) -> tuple[AttemptResult, float | None]:
    """``executive.attempt(judge)`` and, where the driver tracks it (the twin:
    ``SimBaxter.camera_clearance``), the closest the arm came to the camera's housing meanwhile
    (mm; None where it is not tracked or nothing came within the driver's watch distance)."""
    d = getattr(executive, "driver", None)
    tracked = hasattr(d, "camera_clearance")
    if tracked:
        d.camera_clearance = math.inf
    result = executive.attempt(judge)
    mm = 1e3 * d.camera_clearance if tracked and math.isfinite(d.camera_clearance) else None
    return result, (round(mm, 1) if mm is not None else None)


def carried_off(attempts: list[dict], alone: bool) -> list[str]:
    """The objects ``attempts`` carried off (lifted, then off the table): with ``alone`` those an
    attempt lifted by themselves (exactly one object came up), else those lifted together with
    another."""
    return sorted({n for a in attempts if (len(a["held"]) == 1) == alone for n in a["removed"] if n in a["held"]})


def summarise_rounds(attempts: list[dict], rounds: list[dict]) -> dict:
    """The clutter figures of ``rounds`` (each ``round``, ``objects`` placed, ``finished``) from
    their attempts: per round and overall the grasp success rate (successes / attempts), the
    close figures (``close_figures``) and the share cleared (objects carried off alone / objects
    placed).  Carried off alone (a round's ``removed``): an attempt lifted exactly that one
    object, and it then left the table.  Objects lifted together with another in one attempt and
    carried off with it are ``carried_off_together`` (per round the names, overall the share of
    the objects placed), not cleared; objects that left the table without being lifted are
    ``knocked_off``.  Per object also how often it was placed, carried off alone (``removed``)
    and carried off together."""
    per_round = []
    for r in rounds:
        mine = [a for a in attempts if a["round"] == r["round"]]
        removed, together = carried_off(mine, alone=True), carried_off(mine, alone=False)
        knocked = sorted({n for a in mine for n in a["removed"] if n not in a["held"]})
        wins = sum(int(a["success"]) for a in mine)
        outcomes = {o: sum(1 for a in mine if a["outcome"] == o) for o in OUTCOMES}
        per_round.append({"round": r["round"], "finished": r["finished"], "objects": r["objects"],
                          "removed": removed, "carried_off_together": together, "knocked_off": knocked,
                          "attempts": len(mine), "successes": wins,
                          "grasp_success_rate": wins / len(mine) if mine else 0.0, **close_figures(mine),
                          "cleared": len(removed) / len(r["objects"]) if r["objects"] else 0.0,
                          "outcomes": {o: n for o, n in outcomes.items() if n}})
    per = summarise(attempts)["per_object"]
    for r in per_round:
        for name in r["objects"]:
            o = per.setdefault(name, {"attempts": 0, "successes": 0, "outcomes": {}, **close_figures([])})
            o["placed"] = o.get("placed", 0) + 1
            o["removed"] = o.get("removed", 0) + int(name in r["removed"])
            o["carried_off_together"] = o.get("carried_off_together", 0) + int(name in r["carried_off_together"])
    n, placed = len(attempts), sum(len(r["objects"]) for r in per_round)
    return {"per_object": per,
            "grasp_success_rate": sum(int(a["success"]) for a in attempts) / n if n else 0.0,
            "cleared": sum(len(r["removed"]) for r in per_round) / placed if placed else 0.0,
            "carried_off_together": (sum(len(r["carried_off_together"]) for r in per_round) / placed
                                     if placed else 0.0),
            "rounds": per_round}


def write_report(out: Path, meta: dict, attempts: list[dict], rounds: list[dict] | None = None):
    """report.json (atomically) and attempts.csv from the attempts so far; with ``rounds`` (a
    clutter trial's) the clutter figures too (``summarise_rounds``)."""
    report = {**summarise(attempts), **({} if rounds is None else summarise_rounds(attempts, rounds)),
              "n_attempts": len(attempts), "attempts": attempts, "config": meta}
    tmp = out / "report.json.tmp"
    tmp.write_text(json.dumps(report, indent=1))
    os.replace(tmp, out / "report.json")
    with open(out / "attempts.csv.tmp", "w", newline="") as f:
        w = csv.DictWriter(f, CSV_FIELDS if rounds is None else CLUTTER_CSV_FIELDS)
        w.writeheader()
        for a in attempts:
            if rounds is None:
                w.writerow(csv_row(a))
            else:
                w.writerow({"round": a["round"], **csv_row(a), "held": " ".join(a["held"]),
                            "removed": " ".join(a["removed"])})
    os.replace(out / "attempts.csv.tmp", out / "attempts.csv")
    return report


def summary_plot(report: dict, path: Path):
    """Success rate per object and the outcome counts."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    per = report["per_object"]
    names = list(per)
    rates = [100 * per[n]["successes"] / max(per[n]["attempts"], 1) for n in names]
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.5), gridspec_kw={"width_ratios": [3, 2]})
    a.bar(range(len(names)), rates, color="tab:green")
    a.set_xticks(range(len(names)), names, rotation=45, ha="right")
    a.set_ylim(0, 105)
    a.set_ylabel("grasp success (%)")
    cleared = f", {100 * report['cleared']:.0f} % cleared" if "cleared" in report else ""
    a.set_title(f"{report['config'].get('objects')}: {100 * report['success_rate']:.1f} % overall "
                f"({report['n_attempts']} attempts{cleared})")
    oc = {k: v for k, v in report["outcomes"].items() if v}
    b.bar(range(len(oc)), list(oc.values()), color="tab:blue")
    b.set_xticks(range(len(oc)), list(oc), rotation=30, ha="right")
    b.set_title("outcomes")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def print_table(report: dict, stream=sys.stdout):
    """The report's figures as a table: a clutter trial's rounds first, then per object and
    overall the attempts, successes, success rate, first-close success rate and closes per
    attempt."""
    if "rounds" in report:
        print(f"\n{'round':>5s} {'placed':>7s} {'cleared':>8s} {'together':>8s} {'attempts':>8s} {'success':>8s}  "
              "outcomes", file=stream)
        for r in report["rounds"]:
            print(f"{r['round']:5d} {len(r['objects']):7d} {len(r['removed']):8d} "
                  f"{len(r['carried_off_together']):8d} {r['attempts']:8d} {r['successes']:8d}  "
                  f"{', '.join(f'{k} {v}' for k, v in r['outcomes'].items())}", file=stream)
        print(f"grasp success {100 * report['grasp_success_rate']:.1f} %, cleared {100 * report['cleared']:.1f} % "
              f"(carried off alone; together with another {100 * report['carried_off_together']:.1f} %)",
              file=stream)
    print(f"\n{'object':16s} {'attempts':>8s} {'success':>8s} {'rate':>7s} {'1st close':>9s} {'closes':>7s}",
          file=stream)
    for name, o in report["per_object"].items():
        print(f"{name:16s} {o['attempts']:8d} {o['successes']:8d} "
              f"{100 * o['successes'] / max(o['attempts'], 1):6.1f}% "
              f"{100 * o['first_close_success_rate']:8.1f}% {o['closes_per_attempt']:7.2f}",
              file=stream)
    print(f"{'overall':16s} {report['n_attempts']:8d} "
          f"{sum(o['successes'] for o in report['per_object'].values()):8d} {100 * report['success_rate']:6.1f}% "
          f"{100 * report['first_close_success_rate']:8.1f}% {report['closes_per_attempt']:7.2f}",
          file=stream)
    print("(1st close: succeeded on the attempt's first close of the gripper; closes: per attempt)", file=stream)
    print(f"outcomes: {', '.join(f'{k} {v}' for k, v in report['outcomes'].items() if v)}", file=stream)
    print(f"median timings (ms): {report['median_timings_ms']}", file=stream)
    if "min_camera_clearance_mm" in report:
        print(f"closest the arm came to the camera's housing: {report['min_camera_clearance_mm']:.1f} mm",
              file=stream)
    t = report.get("touches")
    if t:
        print(f"{t['touches']} descents stopped on a finger's touch in {t['attempts']} attempts, {t['re_aimed']} "
              f"re-aimed; {t['succeeded']} of those attempts succeeded", file=stream)
        if "object_offset_mm" in t:
            dx, dy = t["object_offset_mm"]
            print(f"the touches put the objects ({dx:+.1f}, {dy:+.1f}) mm (base x, y; rms {t['offset_rms_mm']:.1f} "
                  "mm) from where the camera showed them" + ("; check the hand-eye calibration (docs/calibration.md)"
                                                            if math.hypot(dx, dy) > 3.0 else ""), file=stream)


#: Settings a resumed trial must share with the attempts already in its report.
RESUME_KEYS = ("objects", "objects_file", "model", "tta", "setup", "driver", "seed", "objects_per_round", "fidelity")


def slower(setup: SetupConfig, speed_scale: float | None) -> SetupConfig:
    """``setup`` with ``driver.speed_scale`` lowered to ``speed_scale`` (``--speed-scale``).

    Raises:
        ConfigError: a scale outside (0, 1], or above the setup file's (a command line never speeds
            a robot up past what its file allows).
    """
    if speed_scale is None:
        return setup
    if not 0.0 < speed_scale <= 1.0:
        raise ConfigError(f"--speed-scale must be in (0, 1], got {speed_scale}")
    if speed_scale > setup.driver.speed_scale:
        raise ConfigError(f"--speed-scale {speed_scale:g} is above {setup.source}'s driver.speed_scale "
                          f"{setup.driver.speed_scale:g}: the command line only slows the robot down")
    return dataclasses.replace(setup, driver=dataclasses.replace(setup.driver, speed_scale=speed_scale))


def with_fidelity(setup: SetupConfig, profile: str | None, friction_scale: float | None = None) -> SetupConfig:
    """``setup`` with the fidelity profile ``profile`` (``--fidelity``: ``baxter``, ``ideal`` or
    ``baxter-without-ITEM``) and the pads' friction scaled (``--friction-scale``).

    Raises:
        ConfigError: an unknown profile or item, a scale out of range or without a contact model.
    """
    fid = setup.fidelity
    try:
        if profile is not None:
            base, _, item = profile.partition("-without-")
            fid = Fidelity.named(base)
            if item:
                fid = fid.without(item)
        if friction_scale is not None:
            if fid.contact is None:
                raise FidelityError("--friction-scale needs a contact model (the baxter profile's); this profile "
                                    "has none")
            fid = dataclasses.replace(fid, contact=dataclasses.replace(fid.contact, scale=friction_scale),
                                      profile=f"{fid.profile}-friction-x{friction_scale:g}")
    except FidelityError as exc:
        raise ConfigError(f"--fidelity {profile}: {exc}" if profile else str(exc)) from None
    return dataclasses.replace(setup, fidelity=fid)


def resume_conflicts(previous: dict, now: dict) -> list[str]:
    """What differs between a report's settings (``previous``) and a resumed run's (``now``):
    the scene (an isolated trial's report names none), the ``RESUME_KEYS``, and fewer trials per
    object or rounds than the report already holds (more are fine: the run adds them)."""
    out = []
    if previous and previous.get("scene", "isolated") != now.get("scene", "isolated"):
        out.append(f"scene {previous.get('scene', 'isolated')!r}, now {now.get('scene', 'isolated')!r}")
    out += [f"{k} {previous[k]!r}, now {now.get(k)!r}" for k in RESUME_KEYS
            if k in previous and previous[k] != now.get(k)]
    for key in ("trials_per_object", "rounds"):
        before = previous.get(key)
        if before is not None and key in now and now[key] < before:
            out.append(f"{key} {before}, now {now[key]} (fewer)")
    return out


@dataclass(frozen=True)
class ClutterPlan:
    """The rounds of a clutter trial."""

    scene: str                  # ``twin.sim.clutter.SCENES``
    objects_per_round: int
    rounds: int
    footprints: dict = field(default_factory=dict, compare=False)   # name -> clutter.Footprint
    table: object = field(default=None, compare=False)              # the SceneConfig the rounds fit

    def fits(self, specs: list[ObjectSpec]) -> bool:
        """Whether a round of these objects fits the table (always, where nothing was measured)."""
        if not self.footprints or self.table is None:
            return True
        return clutter.fits(self.scene, [self.footprints[o.name] for o in specs], self.table)


def clutter_plan(args: argparse.Namespace, objects: ObjectSet, scene) -> ClutterPlan | None:
    """The clutter rounds the command line asks for (None: ``--scene isolated``), checked against
    the object set and the table (``scene``, a ``SceneConfig``; ``clutter.check_fits``).

    Raises:
        ConfigError: an unknown scene, an option of the other kind of trial, fewer than one round
            or object per round, more objects per round than the set has (they are distinct) or
            than fit the table.
    """
    if args.scene not in SCENES:
        raise ConfigError(f"unknown --scene {args.scene!r}: known scenes are {', '.join(SCENES)}")
    if args.scene == "isolated":
        given = [o for o, v in (("--objects-per-round", args.objects_per_round), ("--rounds", args.rounds))
                 if v is not None]
        if given:
            raise ConfigError(f"{' and '.join(given)} {'apply' if len(given) > 1 else 'applies'} to the packed and "
                              "pile scenes, not to --scene isolated")
        return None
    if args.trials_per_object is not None:
        raise ConfigError(f"--trials-per-object applies to --scene isolated; a {args.scene} trial runs --rounds "
                          "of --objects-per-round objects")
    plan = ClutterPlan(args.scene, DEFAULT_OBJECTS_PER_ROUND if args.objects_per_round is None
                       else args.objects_per_round, DEFAULT_ROUNDS if args.rounds is None else args.rounds)
    if plan.objects_per_round < 1:
        raise ConfigError(f"--objects-per-round must be at least 1, got {plan.objects_per_round}")
    if plan.rounds < 1:
        raise ConfigError(f"--rounds must be at least 1, got {plan.rounds}")
    if plan.objects_per_round > len(objects):
        raise ConfigError(f"--objects-per-round {plan.objects_per_round} is more than the {len(objects)} objects "
                          f"of the set {objects.name!r} (the objects of a round are all different)")
    footprints = clutter.measure_footprints(objects)
    # Some N of the set must fit (a round whose draw does not is drawn again: round_objects).
    clutter.check_fits(plan.scene, list(footprints.values()), plan.objects_per_round, scene, smallest=True)
    return dataclasses.replace(plan, footprints=footprints, table=scene)


def drop_off_point(setup: SetupConfig) -> tuple[float, float, float]:
    """Where clutter attempts drop what they carried off (m, base frame): ``DROP_OFF_BEYOND_TABLE``
    beyond the table's edge on the grasping arm's side, ``DROP_OFF_ABOVE_TABLE`` above its top."""
    side = -1.0 if setup.driver.arm == "right" else 1.0
    table_z = setup.scene.table_height - setup.robot.base_xyz[2]
    return (DROP_OFF_X, side * (setup.scene.table_y_half + DROP_OFF_BEYOND_TABLE), table_z + DROP_OFF_ABOVE_TABLE)


#: Draws of a round's objects before a round that does not fit the table is given up.
ROUND_DRAWS = 100


def round_objects(objects: ObjectSet, n: int, rng: np.random.Generator,
                  fits: Callable[[list[ObjectSpec]], bool] | None = None) -> list[ObjectSpec]:
    """``n`` different objects of the set, drawn from ``rng`` (a round's, ``round_rng``); where
    ``fits`` says a draw does not fit the round's layout (a large set whose largest objects do not
    go together), drawn again, up to ``ROUND_DRAWS`` times.

    Raises:
        ConfigError: no draw fitted.
    """
    for _ in range(ROUND_DRAWS):
        drawn = [objects.objects[int(i)] for i in rng.choice(len(objects), size=n, replace=False)]
        if fits is None or fits(drawn):
            return drawn
    raise ConfigError(f"no {n} objects of the set {objects.name!r} drawn in {ROUND_DRAWS} tries fit the round; "
                      "use fewer --objects-per-round")


class OperatorStage:
    """A real robot: the operator places each object and confirms the grasp (``GripperJudge``).
    In a clutter round the operator lays out the round's objects and, after each success, names
    the object the robot carried off.

    Args:
        setup: robot and scene of the twin the preview checks on.
        gui: show that twin (the preview) in the PyBullet GUI; without it the driver's preview
            builds a hidden one of its own.
        scene: ``SCENES``, how a clutter round's objects are laid out.
        ask: how the operator is asked (``input``).
    """

    LAYOUTS = {"packed": "upright and close together (a few mm apart)", "pile": "in a pile"}

    def __init__(self, setup: SetupConfig, gui: bool = False, scene: str = "isolated", ask=input):
        self.world = World(setup.robot, setup.scene, gui=True) if gui else None
        self.scene, self.ask = scene, ask
        self.remaining: list[str] = []       # a clutter round's objects still on the table

    def prepare(self, spec, object_index: int, trial: int) -> SuccessJudge:
        self.ask(f"Place the {spec.name} in the workspace and press Enter ")
        return GripperJudge(ask_operator=True, ask=self.ask)

    def prepare_round(self, specs: list[ObjectSpec], rng: np.random.Generator) -> list[str]:
        """Ask for the round's objects on the table (``rng``: the twin's layout, unused here)."""
        self.remaining = [s.name for s in specs]
        self.ask(f"Lay out {', '.join(self.remaining)} in the workspace, {self.LAYOUTS[self.scene]}, "
                 "and press Enter ")
        return list(self.remaining)

    def judge(self) -> SuccessJudge:
        return GripperJudge(ask_operator=True, ask=self.ask)

    def conclude(self, judge: SuccessJudge, result) -> AttemptEffect:
        """After a success, the operator names the object carried off (asked until it is one
        of those on the table)."""
        if not result.success:
            return AttemptEffect(None, [], [])
        name = ""
        while name not in self.remaining:
            name = self.ask(f"Which object did it carry off? [{'/'.join(self.remaining)}] ").strip()
        self.remaining.remove(name)
        return AttemptEffect(name, [name], [name])

    def on_table(self) -> list[str]:
        return list(self.remaining)

    def close(self) -> None:
        if self.world is not None:
            self.world.close()


class OperatorError(RuntimeError):
    """The emulator playing the operator did not answer (``EmulatorOperator``)."""


class EmulatorOperator(OperatorStage):
    """The operator played by the twin that emulates Baxter (``python -m twin.emulate``): each
    object placed through ``/twin/emulator/place`` at the pose the twin's trial draws for that
    attempt (a JSON request naming the object, this trial's seed and the attempt), the "is it
    held?" question answered from ``/twin/emulator/held`` (the object both fingers hold off the
    table, by the emulator's ground truth), the "press Enter" prompts passed.  Isolated trials
    only: the emulator places one object at a time.  ROS subscriptions start at the first
    attempt, on the node the driver started when it connected.

    Args:
        timeout: s, wait this long for the emulator to report an object placed and settled.
    """

    HELD_FRESH = 0.3   # s: the held answer must come from a message received after the question

    def __init__(self, setup: SetupConfig, seed: int, gui: bool = False, timeout: float = 20.0):
        super().__init__(setup, gui=gui, scene="isolated", ask=self._answer)
        self.seed, self.timeout = seed, timeout
        self._placed: dict = {}
        self._held: tuple[str, float] = ("", 0.0)
        self._pub = None

    def _start(self) -> None:
        if self._pub is not None:
            return
        from twin.ros import import_ros

        ros = import_ros()
        String = ros.std_msgs.String
        ros.rospy.Subscriber("/twin/emulator/placed", String, lambda m: self._placed.update(json.loads(m.data)))
        ros.rospy.Subscriber("/twin/emulator/held", String,
                             lambda m: setattr(self, "_held", (m.data, time.monotonic())))
        self._pub = ros.rospy.Publisher("/twin/emulator/place", String, queue_size=1, latch=True)
        self._String = String
        end = time.monotonic() + self.timeout
        while self._pub.get_num_connections() == 0:
            if time.monotonic() > end:
                raise OperatorError(f"no emulator listens on /twin/emulator/place after {self.timeout:g} s: "
                                   "start python -m twin.emulate --objects SET on this ROS master")
            time.sleep(0.05)

    def prepare(self, spec, object_index: int, trial: int) -> SuccessJudge:
        self._start()
        before = self._placed.get("placement", 0)
        self._pub.publish(self._String(json.dumps({"object": spec.name, "seed": self.seed, "trial": trial})))
        end = time.monotonic() + self.timeout
        while not (self._placed.get("object") == spec.name and self._placed.get("placement", 0) > before):
            if time.monotonic() > end:
                raise OperatorError(f"the emulator did not place {spec.name!r} within {self.timeout:g} s "
                                   "(is it running with the same --objects set?)")
            time.sleep(0.05)
        return GripperJudge(ask_operator=True, ask=self._answer)

    def _answer(self, question: str) -> str:
        if "Is the object held" not in question:
            return ""
        asked = time.monotonic()
        while self._held[1] < asked:
            if time.monotonic() > asked + self.HELD_FRESH + 1.0:
                raise OperatorError("the emulator's /twin/emulator/held stopped (no message for over 1 s)")
            time.sleep(0.02)
        return "y" if self._held[0] else "n"


def make_stage(setup: SetupConfig, seed: int, gui: bool, scene: str = "isolated", operator: str = "person"):
    """How this setup's attempts (or clutter rounds, for another ``scene``) are staged and
    judged: by the twin, when the driver is the twin itself, else by the operator (a person, or
    the emulator's ground truth: ``EmulatorOperator``).

    Raises:
        ConfigError: ``operator`` "emulator" with the twin's own driver or a clutter scene.
    """
    if driver_class(setup.driver.type).is_twin:
        if operator != "person":
            raise ConfigError(f"--operator {operator}: the twin's own driver places and judges by itself "
                              "(--operator is for a robot driver's config, e.g. configs/emulated.yaml)")
        return TwinStage(setup, seed, gui=gui) if scene == "isolated" else ClutterStage(setup, scene, gui=gui)
    if operator == "emulator":
        if scene != "isolated":
            raise ConfigError(f"--operator emulator places one object at a time: --scene {scene} needs a person")
        return EmulatorOperator(setup, seed, gui=gui)
    return OperatorStage(setup, gui=gui, scene=scene)


def previous_report(out: Path, resume: bool) -> tuple[list[dict], dict, list[dict]]:
    """The attempts, settings and clutter rounds (none for an isolated trial) of the report in
    ``out`` that ``--resume`` continues (none without ``--resume``: the report is overwritten,
    which is said).

    Raises:
        ConfigError: the report is not a trial report.
    """
    path = out / "report.json"
    if not path.is_file():
        return [], {}, []
    if not resume:
        print(f"note: {path} exists and will be overwritten (use --resume to continue it)")
        return [], {}, []
    try:
        saved = json.loads(path.read_text())
        rounds = [{k: r[k] for k in ("round", "objects", "finished")} for r in saved.get("rounds", [])]
        return saved["attempts"], saved.get("config", {}), rounds
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise ConfigError(f"{path} is not a trial report ({exc}); remove it or drop --resume") from None


def run_attempts(executive: GraspExecutive, stage, todo, out: Path, meta: dict, done: list[dict],
                 overlays: bool) -> dict:
    """Run the attempts ``todo`` (object index, spec, trial), writing the report after each;
    the final report."""
    from tqdm import tqdm

    report = write_report(out, meta, done)
    bar = tqdm(todo, desc="grasp attempts", unit="attempt", dynamic_ncols=True)
    for i, spec, t in bar:
        t0 = time.perf_counter()
        judge = stage.prepare(spec, i, t)
        result, clearance = attempt(executive, judge)
        result.timings_ms["wall"] = 1e3 * (time.perf_counter() - t0)
        rec = {"object": spec.name, "trial": t, **result.to_dict(), "camera_clearance_mm": clearance}
        rec["timings_ms"] = {k: round(v, 1) for k, v in rec["timings_ms"].items()}
        done.append(rec)
        if overlays:
            draw_overlay(result, out / "overlays" / f"{spec.name}_{t:02d}_{result.outcome}.png")
        report = write_report(out, meta, done)
        bar.set_postfix(success=f"{100 * report['success_rate']:.0f}%", last=result.outcome.value)
    return report


def run_rounds(executive: GraspExecutive, stage, objects: ObjectSet, plan: ClutterPlan, seed: int, out: Path,
               meta: dict, done: list[dict], rounds: list[dict], overlays: bool) -> dict:
    """Run the clutter rounds of ``plan`` not finished in ``rounds`` (each ``round``, ``objects``,
    ``finished``), writing the report after each attempt; the final report.

    A round draws its objects and layout from ``round_rng(seed, round)`` and ends when the table
    is clear, after ``MAX_FAILURES_IN_A_ROW`` failed attempts, or after N + 2 attempts.  A round
    found unfinished is dropped, with its attempts, and run again from its start.
    """
    from tqdm import tqdm

    finished = {r["round"] for r in rounds if r["finished"]}
    dropped = sorted({r["round"] for r in rounds} - finished)
    if dropped:
        print(f"note: round(s) {dropped} were interrupted and run again from their start")
    rounds[:] = [r for r in rounds if r["finished"]]
    done[:] = [a for a in done if a["round"] in finished]
    report = write_report(out, meta, done, rounds)
    bar = tqdm([k for k in range(plan.rounds) if k not in finished], desc="clutter rounds", unit="round",
               dynamic_ncols=True)
    for k in bar:
        rng = round_rng(seed, k)
        specs = round_objects(objects, plan.objects_per_round, rng, plan.fits)
        rec = {"round": k, "objects": stage.prepare_round(specs, rng),
               "finished": False}
        rounds.append(rec)
        failures = 0
        executive.forget()
        for t in range(plan.objects_per_round + 2):
            if not stage.on_table() or failures >= MAX_FAILURES_IN_A_ROW:
                break
            t0 = time.perf_counter()
            judge = stage.judge()
            result, clearance = attempt(executive, judge)
            effect = stage.conclude(judge, result)
            result.timings_ms["wall"] = 1e3 * (time.perf_counter() - t0)
            rec_a = {"object": effect.target or NO_TARGET, "trial": t, "round": k, "held": effect.held,
                     "removed": effect.removed, **result.to_dict(), "camera_clearance_mm": clearance}
            rec_a["timings_ms"] = {n: round(v, 1) for n, v in rec_a["timings_ms"].items()}
            done.append(rec_a)
            if overlays:
                draw_overlay(result, out / "overlays" / f"r{k:02d}_{t:02d}_{rec_a['object']}_{result.outcome}.png")
            failures = 0 if result.success else failures + 1
            # The next look at this scene skips where this grasp failed.
            executive.remember_failure(result)
            report = write_report(out, meta, done, rounds)
        rec["finished"] = True
        report = write_report(out, meta, done, rounds)
        bar.set_postfix(success=f"{100 * report['grasp_success_rate']:.0f}%",
                        cleared=f"{100 * report['cleared']:.0f}%")
    return report


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.trials_per_object is not None and args.trials_per_object < 1:
            raise ConfigError(f"--trials-per-object must be at least 1, got {args.trials_per_object}")
        setup = with_fidelity(SetupConfig.from_yaml(args.config), args.fidelity, args.friction_scale)
        setup = slower(setup, args.speed_scale)
        if args.attempts is not None and args.attempts < 1:
            raise ConfigError(f"--attempts must be at least 1, got {args.attempts}")
        objects = load_object_set(args.objects)
        plan = clutter_plan(args, objects, setup.scene)
        if plan is not None and args.attempts is not None:
            raise ConfigError(f"--attempts is for isolated trials; a --scene {plan.scene} run goes by --rounds")
        model_path = resolve_model(args.model)
        driver_class(setup.driver.type)           # an unknown driver type, before anything runs
        intr, _ = setup.intrinsics()
        T_base_camera = setup.extrinsics().matrix
        if args.out.exists() and not args.out.is_dir():
            raise ConfigError(f"--out {args.out} is a file, not a folder")
        out = args.out
        out.mkdir(parents=True, exist_ok=True)
        (out / "overlays").mkdir(exist_ok=True)
        done, previous, rounds = previous_report(out, args.resume)
        table_z = setup.scene.table_height - setup.robot.base_xyz[2]
        box = CropBox(*workspace_crop(intr, T_base_camera, setup.scene.object_x_range, setup.scene.object_y_range,
                                      table_z))
        detector = GraspDetector.from_checkpoint(model_path, box, bf16=False if args.no_bf16 else None, tta=args.tta,
                                                 sparse_kernel=not args.dense,
                                                 kernel_plan=kernel_plan_for(args, previous))
    except (ConfigError, CheckpointError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    trials = DEFAULT_TRIALS_PER_OBJECT if args.trials_per_object is None else args.trials_per_object
    counts = ({"trials_per_object": trials} if plan is None else
              {"scene": plan.scene, "objects_per_round": plan.objects_per_round, "rounds": plan.rounds})
    meta = {"objects": objects.name, "objects_file": objects.source, **counts, "model": str(model_path), "model_name": detector.name, "k": detector.k, "bf16": detector.bf16,
            "tta": detector.tta, "sparse_layers": sum(c.chosen == "sparse" for c in detector.sparse_choices),
            "setup": setup.source, "driver": setup.driver.type, "speed_scale": setup.driver.speed_scale,
            "seed": args.seed,
            "started": dt.datetime.now().isoformat(timespec="seconds"), "crop_box": [box.x0, box.y0, box.side],
            "object_crop_side": getattr(detector, "object_side", None),
            "kernel_plan": detector.kernel_plan.to_dict(), "fidelity": json.loads(json.dumps(setup.fidelity.summary())),
            "command": " ".join(["python -m twin.trial"] + (argv if argv is not None else sys.argv[1:]))}
    changed = resume_conflicts(previous, meta)
    if changed:
        print(f"error: {out / 'report.json'} holds attempts made with other settings ({'; '.join(changed)}); "
              "resume with the same settings, or use another --out", file=sys.stderr)
        return 2

    try:
        stage = make_stage(setup, args.seed, args.gui, args.scene, args.operator)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        try:
            driver = create_driver(setup, world=stage.world)
            driver.connect()
        except (ConfigError, DriverError, RosError) as exc:   # bad options, ROS missing, robot unreachable, ...
            print(f"error: {exc}", file=sys.stderr)
            return 2
        finished = {(a["object"], a["trial"]) for a in done}
        todo = [(i, spec, t) for i, spec in enumerate(objects) for t in range(trials)
                if (spec.name, t) not in finished][:args.attempts]
        drop_at = None if plan is None else drop_off_point(setup)
        with driver:
            executive = GraspExecutive(driver, detector, setup.driver.arm, table_z, setup.workspace,
                                       kinematics=driver.kinematics.get(setup.driver.arm),
                                       config=ExecutiveConfig.from_settings(setup.executive, drop_at=drop_at))
            try:
                driver.gripper_calibrate(setup.driver.arm)
                if plan is None:
                    report = run_attempts(executive, stage, todo, out, meta, done, overlays=not args.no_overlays)
                else:
                    report = run_rounds(executive, stage, objects, plan, args.seed, out, meta, done, rounds,
                                        overlays=not args.no_overlays)
            except OperatorError as exc:
                print(f"error: {exc}; the attempts so far are in {out / 'report.json'} (--resume continues)",
                      file=sys.stderr)
                return 1
            finally:
                executive.close()
    finally:
        stage.close()
    if done:
        summary_plot(report, out / "summary.png")
    print_table(report)
    print(f"report: {out / 'report.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
