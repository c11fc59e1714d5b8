"""Command line of the data generator.

    python -m twin.datagen --objects POOL --scenes N --out DIR [--workers W] [--seed S] [--distractors]
                           [--camera-jitter M] [--camera-rotation-jitter DEG]
                           [--scene isolated|packed|pile] [--objects-per-scene N] [--ray ADDRESS]

POOL: ``train`` (random_urdfs 000-799 rescaled, and primitives), ``validation`` (800-899),
``primitives``, ``random_urdfs:A-B``, or an object-set name / YAML file for your own objects.
Run it again with the same arguments (or a larger ``--scenes``) to resume or extend a run.

``--scene packed`` or ``pile`` makes cluttered scenes, laid out as ``python -m twin.trial
--scene`` lays them out: N objects (default 5) packed upright close together, or dropped from a box
that is then removed; every object gets candidates, and each is tried among the others (a grasp
that touches a neighbour on the way down or lifts two objects is not a success).
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from twin import cluster
from twin.config import ConfigError
from twin.datagen.candidates import CandidateConfig
from twin.datagen.generate import GenerationConfig, run
from twin.datagen.scene import Randomisation
from twin.sim.clutter import SCENES as CLUTTER_SCENES

#: The most objects a cluttered scene takes (the labels image is 8-bit; more do not fit the region).
MAX_OBJECTS_PER_SCENE = 10


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m twin.datagen", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    p.add_argument("--objects", required=True, help="object pool (see below)")
    p.add_argument("--scenes", type=int, required=True, help="scenes 0..N-1 (finished ones are skipped)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--workers", type=int, default=None,
                   help="parallel processes (default 1); with --ray, Ray workers (default one per CPU of the cluster)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--antipodal", type=int, default=CandidateConfig.antipodal, help="antipodal candidates per scene")
    p.add_argument("--random", type=int, default=CandidateConfig.random, help="random candidates per scene")
    p.add_argument("--primitive-fraction", type=float, default=None,
                   help="share of primitive objects (default: 0.25 for train, 0 otherwise)")
    p.add_argument("--no-noise", action="store_true", help="stereo depth = perfect depth")
    p.add_argument("--distractors", action="store_true",
                   help="paper, a mat, tape, a table texture, a table edge in view and a random light "
                        "on the table (twin.config.SceneConfig.distractors); labels stay on the objects")
    p.add_argument("--camera-jitter", type=float, default=Randomisation.camera_translation,
                   help="m, std of the camera position per axis around its mount (default %(default)s; "
                        "0.03 spreads the views over the +-6 cm that python -m twin.mounts tries)")
    p.add_argument("--camera-rotation-jitter", type=float, default=Randomisation.camera_rotation_deg,
                   help="degrees, std of the camera orientation per axis (default %(default)s)")
    p.add_argument("--scene", default="isolated", choices=("isolated",) + CLUTTER_SCENES,
                   help="one object per scene (default), or several packed close together or in a pile")
    p.add_argument("--objects-per-scene", type=int, default=GenerationConfig.objects_per_scene,
                   help="objects of a packed or pile scene (default %(default)s)")
    p.add_argument("--fidelity", default="baxter", choices=("baxter", "ideal"),
                   help="the physics and camera the scenes are made and their labels tried with (twin.fidelity): "
                        "baxter (default: the coupled gripper, rubber pads, the D435's artefacts, as the trial's "
                        "twin has them) or ideal")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--resume", action="store_true",
                   help="continue the run in --out, refused where there is none (without it, a run there "
                        "is continued too, and a new one started where there is none)")
    cluster.add_ray_argument(p, "the scenes")
    return p


def usage_error(args) -> str | None:
    """What is wrong with the command line's numbers, or None."""
    if args.scenes < 1:
        return f"--scenes must be >= 1, got {args.scenes}"
    if args.workers is not None and args.workers < 1:
        return f"--workers must be >= 1, got {args.workers}"
    if args.antipodal < 0 or args.random < 0 or args.antipodal + args.random < 1:
        return (f"--antipodal and --random must be >= 0 with at least one candidate per scene, "
                f"got {args.antipodal} and {args.random}")
    if args.primitive_fraction is not None and not 0.0 <= args.primitive_fraction <= 1.0:
        return f"--primitive-fraction must be in [0, 1], got {args.primitive_fraction}"
    if not 0.0 <= args.camera_jitter <= 0.1:
        return f"--camera-jitter must be in [0, 0.1] m, got {args.camera_jitter}"
    if not 0.0 <= args.camera_rotation_jitter <= 10.0:
        return f"--camera-rotation-jitter must be in [0, 10] degrees, got {args.camera_rotation_jitter}"
    if args.scene != "isolated" and not 2 <= args.objects_per_scene <= MAX_OBJECTS_PER_SCENE:
        return (f"--objects-per-scene must be in [2, {MAX_OBJECTS_PER_SCENE}] for a {args.scene} scene, "
                f"got {args.objects_per_scene}")
    return None


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    bad = usage_error(args) or cluster.ray_problem(args.ray)
    if not bad and args.resume and not (Path(args.out) / "run.json").is_file():
        bad = f"--resume: {args.out} holds no run to continue (no run.json)"
    if bad:
        print(f"error: {bad}", file=sys.stderr)
        return 2
    cfg = GenerationConfig(objects=args.objects, seed=args.seed, primitive_fraction=args.primitive_fraction,
                           candidates=dataclasses.replace(CandidateConfig(), antipodal=args.antipodal,
                                                          random=args.random),
                           randomisation=dataclasses.replace(Randomisation(), camera_translation=args.camera_jitter,
                                                             camera_rotation_deg=args.camera_rotation_jitter),
                           noise=not args.no_noise, distractors=args.distractors, scene=args.scene,
                           objects_per_scene=args.objects_per_scene if args.scene != "isolated"
                           else GenerationConfig.objects_per_scene, fidelity=args.fidelity)
    try:
        s = run(args.out, args.scenes, cfg, workers=args.workers or (0 if args.ray else 1),
                progress=not args.no_progress, ray=args.ray)
    except (ConfigError, cluster.ClusterError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    where = f" on {s['nodes']} Ray node(s)" if s.get("backend") == "ray" else ""
    print(f"{s['scenes_this_run']} scenes in {s['minutes']:.2f} min with {s['workers']} worker(s){where}: "
          f"{s['scenes_per_minute']:.1f} scenes/minute; {s['grasps_this_run']} successful grasps of "
          f"{s['attempts_this_run']} attempts")
    print(f"{args.out}: {s['total_scenes']} scenes, {s['total_scenes_with_grasps']} with grasps, "
          f"{s['total_grasps']} grasps, {s['total_objects_with_grasps']} objects with grasps"
          + (f"; {s['errors_this_run']} scene(s) failed (see manifest.jsonl)" if s["errors_this_run"] else ""))
    return 0
