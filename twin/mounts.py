"""The trial over a spread of camera mounts: does perception hold where the camera really is?

    python -m twin.mounts [--objects set1] [--trials-per-object 3] [--seed 7]
                          [--error mount|calibration] [--mounts N] [--config FILE]
                          [--out mounts_out] [--resume] [--no-overlays] [--model ...]
                          [--workers N] [--ray ADDRESS] [--kernel-plan FILE]

Two kinds of error, each a list of camera poses around the setup's own (``--config``'s
``camera.extrinsics``, the design mount by default):

* ``mount`` (default): the camera is somewhere else, and the executive knows it.  The twin renders
  from the moved pose and the frames carry that pose (a calibrated, non-design mount).  Up to
  ±6 cm and ±6 degrees.
* ``calibration``: the camera is at the design mount, but the executive uses a pose that is off by
  a calibration-sized error (up to ±5 mm and ±0.5 degrees): the twin renders from the true pose,
  the frames carry the calibrated one.

Mount 0 is the setup's own, unchanged; the others are fixed (listed in ``MOUNT_OFFSETS`` and
``CALIBRATION_OFFSETS``, so every run and every machine tries the same ones), and ``--mounts N``
above their number adds random ones of the same size drawn from ``--seed``.  Translations are in
the base frame (x forward, y left, z up), rotations about the camera's own axes (roll about the
optical axis, pitch about its x axis: down is positive, yaw about its y axis: left is positive).

Each mount is one ``twin.trial`` run in ``--out/mount_<i>/`` with its own setup file there (run it
again with ``python -m twin.trial --config --out/mount_<i>/setup.yaml``); ``--resume`` finishes
an interrupted sweep.  ``--workers N`` runs N mounts at once in processes of this machine,
``--ray ADDRESS`` as Ray tasks (``local``, ``auto``, ``ray://HOST:PORT``; one worker per CPU of the
cluster, each mount's folder written by its worker, so ``--out`` must be on a filesystem every node
mounts at the same path; docs/cluster.md); the report is the same attempt by attempt.  Writes ``--out/mounts.json`` (per mount: offsets, successes, attempts,
outcomes) as it goes and prints a table.  Exit code 0 when the sweep ran, 2 on bad input.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from scipy.spatial.transform import Rotation

from twin import cluster, paths
from twin.config import ConfigError, Extrinsics, SetupConfig, save_extrinsics

#: Moved mounts: (dx, dy, dz) m in the base frame, (roll, pitch, yaw) degrees about the camera's
#: axes.  The first is the mount that put the right arm in the crop (6 cm back, 5 cm left, 5 cm
#: up, rolled 3 degrees), the second a lower one; the rest spread over the box's corners and faces.
MOUNT_OFFSETS = (
    ((-0.06, 0.05, 0.05), (3.0, 0.0, 0.0)),
    ((0.06, 0.0, -0.06), (-2.0, 0.0, 0.0)),
    ((0.0, -0.06, 0.0), (0.0, 0.0, -6.0)),
    ((0.0, 0.06, 0.0), (0.0, 0.0, 6.0)),
    ((-0.04, -0.04, 0.06), (0.0, 6.0, 0.0)),
    ((0.04, 0.04, -0.04), (0.0, -6.0, 0.0)),
    ((-0.06, -0.06, -0.06), (-6.0, -4.0, 4.0)),
    ((0.06, 0.06, 0.06), (6.0, 4.0, -4.0)),
)
#: Calibration errors, of the size a hand-eye calibration leaves: 5 mm and 0.5 degrees.
CALIBRATION_OFFSETS = (
    ((0.005, 0.0, 0.0), (0.0, 0.0, 0.0)),
    ((0.0, 0.005, 0.0), (0.0, 0.0, 0.0)),
    ((0.0, 0.0, -0.005), (0.0, 0.0, 0.0)),
    ((0.0, 0.0, 0.0), (0.5, 0.0, 0.0)),
    ((0.0, 0.0, 0.0), (0.0, 0.5, 0.0)),
    ((0.0, 0.0, 0.0), (0.0, 0.0, -0.5)),
    ((-0.005, -0.005, 0.005), (-0.5, 0.5, 0.5)),
    ((0.005, 0.005, 0.005), (0.5, -0.5, -0.5)),
)
LIMITS = {"mount": (0.06, 6.0), "calibration": (0.005, 0.5)}


@dataclass(frozen=True)
class Mount:
    """One camera pose of the sweep, as offsets from the setup's own."""

    index: int
    translation: tuple[float, float, float]      # m, base frame
    rotation_deg: tuple[float, float, float]     # roll, pitch, yaw about the camera's axes

    def apply(self, T_base_camera: np.ndarray) -> np.ndarray:
        """The moved ``T_base_camera`` (4x4, m)."""
        T = np.array(T_base_camera, dtype=float)
        roll, pitch, yaw = np.radians(self.rotation_deg)
        # Optical frame: z forward, x right, y down.  Pitch down = about -x; yaw left = about -y.
        R = Rotation.from_rotvec([0.0, 0.0, roll]) * Rotation.from_rotvec([-pitch, 0.0, 0.0]) \
            * Rotation.from_rotvec([0.0, -yaw, 0.0])
        T[:3, :3] = T[:3, :3] @ R.as_matrix()
        T[:3, 3] = T[:3, 3] + np.asarray(self.translation)
        return T

    def to_dict(self) -> dict:
        return {"index": self.index, "translation_mm": [round(1e3 * v, 1) for v in self.translation],
                "rotation_deg": [round(v, 2) for v in self.rotation_deg]}


def mounts(kind: str, n: int, seed: int) -> list[Mount]:
    """Mount 0 (no offset), the fixed ones of ``kind``, then random ones up to ``n`` in all.

    Raises:
        ConfigError: an unknown kind or fewer than 2 mounts.
    """
    if kind not in LIMITS:
        raise ConfigError(f"--error must be one of {sorted(LIMITS)}, got {kind!r}")
    if n < 2:
        raise ConfigError(f"--mounts must be at least 2 (the setup's own and one more), got {n}")
    fixed = MOUNT_OFFSETS if kind == "mount" else CALIBRATION_OFFSETS
    out = [Mount(0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))]
    out += [Mount(i + 1, t, r) for i, (t, r) in enumerate(fixed[:n - 1])]
    rng = np.random.default_rng(seed)
    t_max, r_max = LIMITS[kind]
    while len(out) < n:
        out.append(Mount(len(out), tuple(float(v) for v in rng.uniform(-t_max, t_max, 3)),
                         tuple(float(v) for v in rng.uniform(-r_max, r_max, 3))))
    return out


def write_setup(setup: SetupConfig, mount: Mount, kind: str, folder: Path) -> Path:
    """The setup file of one mount in ``folder`` (its transform file beside it): the setup's own
    with the camera moved (``mount``) or its calibration off (``calibration``).  Paths absolute,
    so the file runs from anywhere."""
    folder.mkdir(parents=True, exist_ok=True)
    design = setup.extrinsics()
    moved = Extrinsics(design.parent, design.child, mount.apply(design.matrix), source=str(folder))
    ext = folder / "T_base_camera.yaml"
    how = "moved mount" if kind == "mount" else "calibration error"
    save_extrinsics(ext, moved, method=f"twin.mounts: {how} {mount.to_dict()}")
    raw = json.loads(json.dumps(setup.raw))         # a plain deep copy of the setup's YAML
    base = Path(setup.source).resolve().parent
    if "robot" in raw:
        raw["robot"] = str((base / raw["robot"]).resolve())
    cam = raw["camera"]
    cam["intrinsics"] = str(setup.camera.intrinsics.resolve())
    true = setup.camera.true_extrinsics or setup.camera.extrinsics
    cam["extrinsics"] = str(Path(ext).resolve())
    if kind == "mount":
        cam.pop("true_extrinsics", None)
    else:
        cam["true_extrinsics"] = str(Path(true).resolve())
    path = folder / "setup.yaml"
    path.write_text(f"# twin.mounts, mount {mount.index} ({how}) of {setup.source}\n"
                    + yaml.safe_dump(raw, sort_keys=False))
    return path


def run_mount(task) -> tuple[int, int, dict | None]:
    """One mount's trial (a task: in this process, a pool's or a Ray worker's): ``(mount index,
    the trial's exit code, the mount's summary)``; the trial's folder is written where it runs."""
    from twin import trial

    m, trial_argv, trial_dir = task
    print(f"mount {m.index}: offsets {m.to_dict()['translation_mm']} mm, {m.to_dict()['rotation_deg']} deg",
          flush=True)
    rc = trial.main(trial_argv)
    if rc != 0:
        return m.index, rc, None
    report = json.loads((Path(trial_dir) / "report.json").read_text())
    n = report["n_attempts"]
    ok = sum(a["success"] for a in report["attempts"])
    return m.index, 0, {**m.to_dict(), "attempts": n, "successes": ok, "success_rate": ok / n if n else None,
                        "outcomes": {k: v for k, v in report["outcomes"].items() if v}}


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m twin.mounts", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--objects", default="set1", help="object set (default set1)")
    p.add_argument("--trials-per-object", type=int, default=3, help="attempts per object and mount (default 3)")
    p.add_argument("--seed", type=int, default=7, help="seed of placements, noise and random mounts (default 7)")
    p.add_argument("--error", default="mount", help="mount (the camera moved) or calibration (its pose off)")
    p.add_argument("--mounts", type=int, default=9, help="mounts in all, the setup's own first (default 9)")
    p.add_argument("--only", type=int, nargs="*", default=None, help="run only these mount indices")
    p.add_argument("--config", default=None, help="the setup whose camera is moved (default configs/sim.yaml)")
    p.add_argument("--model", default="default", help="as twin.trial's --model")
    p.add_argument("--out", type=Path, default=Path("mounts_out"), help="output folder (default mounts_out)")
    p.add_argument("--resume", action="store_true", help="finish an interrupted sweep in --out")
    p.add_argument("--no-overlays", action="store_true", help="no overlay images (as twin.trial's)")
    p.add_argument("--kernel-plan", type=Path, default=None,
                   help="as twin.trial's: one kernel plan for every mount (on a cluster of unlike machines, "
                        "the same numbers on every node)")
    p.add_argument("--workers", type=int, default=None,
                   help="mounts run at once (default 1; with --ray, one per CPU of the cluster)")
    cluster.add_ray_argument(p, "the mounts (one trial each)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        problem = cluster.ray_problem(args.ray)
        if problem:
            raise ConfigError(problem)
        if args.workers is not None and args.workers < 1:
            raise ConfigError(f"--workers must be >= 1, got {args.workers}")
        setup = SetupConfig.from_yaml(args.config or paths.CONFIGS_DIR / "sim.yaml")
        if setup.driver.type != "sim":
            raise ConfigError(f"{setup.source}: the mount sweep moves the twin's camera: driver.type must be "
                              f"'sim', got {setup.driver.type!r}")
        sweep = mounts(args.error, args.mounts, args.seed)
        if args.only is not None:
            bad = [i for i in args.only if not 0 <= i < len(sweep)]
            if bad:
                raise ConfigError(f"--only {bad}: mounts are numbered 0 to {len(sweep) - 1}")
            sweep = [m for m in sweep if m.index in args.only]
        if args.out.exists() and not args.out.is_dir():
            raise ConfigError(f"--out {args.out} is a file, not a folder")
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    summary_path = args.out / "mounts.json"
    results = {}
    sweep_id = {"error": args.error, "objects": args.objects, "seed": args.seed,
                "trials_per_object": args.trials_per_object, "setup": str(Path(setup.source).resolve()),
                "model": args.model}
    if summary_path.is_file():
        before = json.loads(summary_path.read_text())
        if not args.resume:
            print(f"error: {summary_path} holds a sweep already: --resume to finish it, or another --out",
                  file=sys.stderr)
            return 2
        differ = {k: (before.get(k), v) for k, v in sweep_id.items() if before.get(k) != v}
        offsets = {int(k): (v["translation_mm"], v["rotation_deg"]) for k, v in before.get("mounts", {}).items()}
        now = {m.index: (m.to_dict()["translation_mm"], m.to_dict()["rotation_deg"]) for m in sweep}
        differ.update({f"mount {i}": (offsets[i], now[i]) for i in offsets if i in now and offsets[i] != now[i]})
        if differ:
            print(f"error: --resume: {summary_path} was another sweep: " +
                  "; ".join(f"{k} was {a!r}, now {b!r}" for k, (a, b) in differ.items()), file=sys.stderr)
            return 2
        results = {int(k): v for k, v in before.get("mounts", {}).items()}
    tasks = []
    for m in sweep:
        folder = (args.out / f"mount_{m.index}").resolve()    # absolute: a cluster's workers start elsewhere
        cfg = write_setup(setup, m, args.error, folder)
        trial_argv = ["--objects", args.objects, "--trials-per-object", str(args.trials_per_object),
                      "--seed", str(args.seed), "--config", str(cfg), "--out", str(folder / "trial"),
                      "--model", args.model, *(["--no-overlays"] if args.no_overlays else []),
                      *(["--kernel-plan", str(args.kernel_plan.resolve())] if args.kernel_plan else [])]
        if args.resume and (folder / "trial" / "report.json").is_file():
            trial_argv.append("--resume")
        tasks.append((m, trial_argv, str(folder / "trial")))
    bar = None
    if args.ray is not None:
        from tqdm import tqdm
        bar = tqdm(total=len(tasks), desc="mounts", unit="mount", dynamic_ncols=True)
    try:
        with contextlib.closing(cluster.imap(run_mount, tasks, args.workers or (0 if args.ray else 1),
                                             ray=args.ray, shared=args.out)) as done:
            for index, rc, entry in done:
                if rc != 0:
                    print(f"error: the trial of mount {index} exited {rc}", file=sys.stderr)
                    return rc
                results[index] = entry
                summary_path.write_text(json.dumps({**sweep_id, "mounts": {str(k): v for k, v in sorted(results.items())}},
                                                   indent=2))
                if bar is not None:
                    bar.update(1)
    except cluster.ClusterError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    finally:
        if bar is not None:
            bar.close()
    print(f"\n{'mount':>5}  {'offset (mm)':>22}  {'rotation (deg)':>20}  success")
    for i, r in sorted(results.items()):
        t = ", ".join(f"{v:+.0f}" for v in r["translation_mm"])
        rot = ", ".join(f"{v:+.1f}" for v in r["rotation_deg"])
        others = ", ".join(f"{k} {v}" for k, v in r["outcomes"].items() if k != "success")
        rate = "-" if r["success_rate"] is None else f"{100 * r['success_rate']:.0f} %"
        print(f"{i:>5}  {t:>22}  {rot:>20}  {r['successes']}/{r['attempts']} ({rate})"
              + (f"  [{others}]" if others else ""))
    rates = [r["success_rate"] for r in results.values() if r["success_rate"] is not None]
    print(f"worst mount: {'-' if not rates else f'{100 * min(rates):.0f} %'}; summary: {summary_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
