"""The trial runner: repeated grasp attempts on an object set, with a report.

    python -m twin.trial --objects set1 [--trials-per-object N] [--model default|PATH]
                         [--config FILE] [--seed S] [--gui] [--out DIR] [--resume]

In the twin each attempt places one object anew at a random pose on the table (from a generator
seeded by ``--seed``, the object and the trial number, so a resumed run places the same way),
runs the grasp executive and judges success from the object's pose: at least 10 cm above its
rest height and between the fingers after a 1 s hold.  With a real-robot config the operator
places the objects and success is judged from the gripper.

Writes as it goes, into ``--out``: ``report.json``, ``attempts.csv``, ``overlays/*.png`` (the
frame with the chosen rectangle and the Q map) and, at the end, ``summary.png``.
Exit codes: 0 the run completed; 2 bad input (missing checkpoint, unknown object set,
malformed config).
"""
from __future__ import annotations

import argparse
import csv
import datetime as dt
import json
import os
import statistics
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from twin import paths
from twin.config import ConfigError, SetupConfig
from twin.perception.preprocess import CropBox
from twin.perception.detector import GraspDetector
from twin.drivers import DriverError, create_driver, driver_class
from twin.ros import RosError
from twin.executive import ExecutiveConfig, GraspExecutive, GripperJudge, SuccessJudge, csv_columns, csv_row
from twin.outcomes import OUTCOMES
from twin.nets.checkpoint import CheckpointError
from twin.nets.tta import TTA_MODES
from twin.objects import load_object_set
from twin.perception.crop import workspace_crop
from twin.sim.stage import TwinJudge, TwinStage, attempt_rng  # noqa: F401 (TwinJudge, attempt_rng: re-exported)
from twin.sim.world import World

DEFAULT_MODEL = paths.CHECKPOINTS_DIR / "sparse-grconvnet-k10.pt"
MODELS = {"default": DEFAULT_MODEL, "sparse-grconvnet": DEFAULT_MODEL,
          "sparse-ginnet": paths.CHECKPOINTS_DIR / "sparse-ginnet-k50.pt"}
CSV_FIELDS = csv_columns()


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m twin.trial", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--objects", default="set1", help="object set name or YAML path (default set1)")
    p.add_argument("--trials-per-object", type=int, default=5, help="attempts per object (default 5)")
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
    return p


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


def summarise(attempts: list[dict]) -> dict:
    """Per-object counts, the overall success rate and timing medians."""
    per = {}
    for a in attempts:
        o = per.setdefault(a["object"], {"attempts": 0, "successes": 0, "outcomes": {}})
        o["attempts"] += 1
        o["successes"] += int(a["success"])
        o["outcomes"][a["outcome"]] = o["outcomes"].get(a["outcome"], 0) + 1
    n = len(attempts)
    rate = sum(int(a["success"]) for a in attempts) / n if n else 0.0
    med = {}
    for k in ("perception", "self_mask", "planning", "execution", "wall"):
        vals = [a["timings_ms"][k] for a in attempts if a["timings_ms"].get(k) is not None]
        if vals:
            med[k] = round(statistics.median(vals), 1)
    outcomes = {o: sum(1 for a in attempts if a["outcome"] == o) for o in OUTCOMES}
    return {"success_rate": rate, "per_object": per, "outcomes": outcomes, "median_timings_ms": med}


def write_report(out: Path, meta: dict, attempts: list[dict]):
    """report.json (atomically) and attempts.csv from the attempts so far."""
    report = {**summarise(attempts), "n_attempts": len(attempts), "attempts": attempts, "config": meta}
    tmp = out / "report.json.tmp"
    tmp.write_text(json.dumps(report, indent=1))
    os.replace(tmp, out / "report.json")
    with open(out / "attempts.csv.tmp", "w", newline="") as f:
        w = csv.DictWriter(f, CSV_FIELDS)
        w.writeheader()
        for a in attempts:
            w.writerow(csv_row(a))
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
    a.set_title(f"{report['config'].get('objects')}: {100 * report['success_rate']:.1f} % overall "
                f"({report['n_attempts']} attempts)")
    oc = {k: v for k, v in report["outcomes"].items() if v}
    b.bar(range(len(oc)), list(oc.values()), color="tab:blue")
    b.set_xticks(range(len(oc)), list(oc), rotation=30, ha="right")
    b.set_title("outcomes")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def print_table(report: dict, stream=sys.stdout):
    print(f"\n{'object':16s} {'attempts':>8s} {'success':>8s} {'rate':>7s}", file=stream)
    for name, o in report["per_object"].items():
        print(f"{name:16s} {o['attempts']:8d} {o['successes']:8d} {100 * o['successes'] / o['attempts']:6.1f}%",
              file=stream)
    print(f"{'overall':16s} {report['n_attempts']:8d} "
          f"{sum(o['successes'] for o in report['per_object'].values()):8d} {100 * report['success_rate']:6.1f}%",
          file=stream)
    print(f"outcomes: {', '.join(f'{k} {v}' for k, v in report['outcomes'].items() if v)}", file=stream)
    print(f"median timings (ms): {report['median_timings_ms']}", file=stream)


#: Settings a resumed trial must share with the attempts already in its report.
RESUME_KEYS = ("objects", "objects_file", "model", "tta", "setup", "driver", "seed")


def resume_conflicts(previous: dict, now: dict) -> list[str]:
    """What differs between a report's settings (``previous``) and a resumed run's (``now``):
    the ``RESUME_KEYS``, and fewer trials per object than the report already holds (more are
    fine: the run adds them)."""
    out = [f"{k} {previous[k]!r}, now {now.get(k)!r}" for k in RESUME_KEYS
           if k in previous and previous[k] != now.get(k)]
    before = previous.get("trials_per_object")
    if before is not None and now["trials_per_object"] < before:
        out.append(f"trials_per_object {before}, now {now['trials_per_object']} (fewer)")
    return out


class OperatorStage:
    """A real robot: the operator places each object and confirms the grasp (``GripperJudge``).

    Args:
        setup: robot and scene of the twin the preview checks on.
        gui: show that twin (the preview) in the PyBullet GUI; without it the driver's preview
            builds a hidden one of its own.
    """

    def __init__(self, setup: SetupConfig, gui: bool = False):
        self.world = World(setup.robot, setup.scene, gui=True) if gui else None

    def prepare(self, spec, object_index: int, trial: int) -> SuccessJudge:
        input(f"Place the {spec.name} in the workspace and press Enter ")
        return GripperJudge(ask_operator=True)

    def close(self) -> None:
        if self.world is not None:
            self.world.close()


def make_stage(setup: SetupConfig, seed: int, gui: bool):
    """How this setup's attempts are staged and judged: by the twin, when the driver is the
    twin itself, else by the operator."""
    if driver_class(setup.driver.type).is_twin:
        return TwinStage(setup, seed, gui=gui)
    return OperatorStage(setup, gui=gui)


def previous_report(out: Path, resume: bool) -> tuple[list[dict], dict]:
    """The attempts and settings of the report in ``out`` that ``--resume`` continues
    (none without ``--resume``: the report is overwritten, which is said).

    Raises:
        ConfigError: the report is not a trial report.
    """
    path = out / "report.json"
    if not path.is_file():
        return [], {}
    if not resume:
        print(f"note: {path} exists and will be overwritten (use --resume to continue it)")
        return [], {}
    try:
        saved = json.loads(path.read_text())
        return saved["attempts"], saved.get("config", {})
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
        result = executive.attempt(judge)
        result.timings_ms["wall"] = 1e3 * (time.perf_counter() - t0)
        rec = {"object": spec.name, "trial": t, **result.to_dict()}
        rec["timings_ms"] = {k: round(v, 1) for k, v in rec["timings_ms"].items()}
        done.append(rec)
        if overlays:
            draw_overlay(result, out / "overlays" / f"{spec.name}_{t:02d}_{result.outcome}.png")
        report = write_report(out, meta, done)
        bar.set_postfix(success=f"{100 * report['success_rate']:.0f}%", last=result.outcome.value)
    return report


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.trials_per_object < 1:
            raise ConfigError(f"--trials-per-object must be at least 1, got {args.trials_per_object}")
        setup = SetupConfig.from_yaml(args.config)
        objects = load_object_set(args.objects)
        model_path = resolve_model(args.model)
        driver_class(setup.driver.type)           # an unknown driver type, before anything runs
        intr, _ = setup.intrinsics()
        T_base_camera = setup.extrinsics().matrix
        if args.out.exists() and not args.out.is_dir():
            raise ConfigError(f"--out {args.out} is a file, not a folder")
        out = args.out
        out.mkdir(parents=True, exist_ok=True)
        (out / "overlays").mkdir(exist_ok=True)
        done, previous = previous_report(out, args.resume)
        table_z = setup.scene.table_height - setup.robot.base_xyz[2]
        box = CropBox(*workspace_crop(intr, T_base_camera, setup.scene.object_x_range, setup.scene.object_y_range,
                                      table_z))
        detector = GraspDetector.from_checkpoint(model_path, box, bf16=False if args.no_bf16 else None, tta=args.tta,
                                                 sparse_kernel=not args.dense)
    except (ConfigError, CheckpointError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    meta = {"objects": objects.name, "objects_file": objects.source, "trials_per_object": args.trials_per_object,
            "model": str(model_path), "model_name": detector.name, "k": detector.k, "bf16": detector.bf16,
            "tta": detector.tta, "sparse_layers": sum(c.chosen == "sparse" for c in detector.sparse_choices),
            "setup": setup.source, "driver": setup.driver.type, "seed": args.seed,
            "started": dt.datetime.now().isoformat(timespec="seconds"), "crop_box": [box.x0, box.y0, box.side],
            "object_crop_side": getattr(detector, "object_side", None),
            "command": " ".join(["python -m twin.trial"] + (argv if argv is not None else sys.argv[1:]))}
    changed = resume_conflicts(previous, meta)
    if changed:
        print(f"error: {out / 'report.json'} holds attempts made with other settings ({'; '.join(changed)}); "
              "resume with the same settings, or use another --out", file=sys.stderr)
        return 2

    stage = make_stage(setup, args.seed, args.gui)
    try:
        try:
            driver = create_driver(setup, world=stage.world)
            driver.connect()
        except (ConfigError, DriverError, RosError) as exc:   # bad options, ROS missing, robot unreachable, ...
            print(f"error: {exc}", file=sys.stderr)
            return 2
        finished = {(a["object"], a["trial"]) for a in done}
        todo = [(i, spec, t) for i, spec in enumerate(objects) for t in range(args.trials_per_object)
                if (spec.name, t) not in finished]
        with driver:
            executive = GraspExecutive(driver, detector, setup.driver.arm, table_z, setup.workspace,
                                       kinematics=driver.kinematics.get(setup.driver.arm),
                                       config=ExecutiveConfig(guard_force=setup.driver.guard_force))
            try:
                driver.gripper_calibrate(setup.driver.arm)
                report = run_attempts(executive, stage, todo, out, meta, done, overlays=not args.no_overlays)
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
