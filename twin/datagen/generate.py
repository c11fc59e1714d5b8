"""Generate grasp data: scenes -> attempts -> Jacquard-layout files, in parallel and resumable.

Output folder layout (read by ``twin.datasets.JacquardSource`` / ``make_dataset("twin", ...)``)::

    DIR/run.json                                   the run's settings (checked on resume)
    DIR/manifest.jsonl                             one line per finished scene, appended
    DIR/runs.jsonl                                 one line per invocation: scenes, scenes/minute,
                                                   the machine and package versions
    DIR/<object>/<scene>_<object>_RGB.png          the workspace crop, S x S (about 278 px)
    DIR/<object>/<scene>_<object>_perfect_depth.tiff   float32 m, 0 = nothing
    DIR/<object>/<scene>_<object>_stereo_depth.tiff    float32 m with D435 noise, 0 = invalid
    DIR/<object>/<scene>_<object>_mask.png         object pixels 255
    DIR/<object>/<scene>_<object>_grasps.txt       successful grasps, x;y;theta_deg;opening;jaw (crop px)
    DIR/<object>/<scene>_<object>_meta.json        object, its pose, camera, every attempt
    DIR/<object>/<scene>_<object>_objects.png      cluttered scenes: which object each pixel shows
                                                   (0 none, i + 1 the meta file's objects[i])

A cluttered scene (``GenerationConfig.scene`` "packed" or "pile": several objects laid out as the
clutter trials lay them out) is one view whose ``<object>`` folder is named after the scene
(``packed000012``); its grasps are those found on every object, each tried among its neighbours:
one that touches a neighbour on the way down or lifts two objects is not a success.

Scenes with no successful grasp write no image files (a training image needs a grasp) but are
in the manifest with ``"grasps": 0``.  A scene's files are written under temporary names and
renamed, the meta file last, and its manifest line is appended after that: a scene is done when
its manifest line exists.  Scene ``i`` draws everything from
``np.random.default_rng(SeedSequence(seed, spawn_key=(i,)))`` in a fresh physics client, so the
output depends only on the seed, never on the number of workers or on interruptions.
"""
from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import shutil
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np

from twin import cluster
from twin.config import ConfigError, RobotConfig, SceneConfig
from twin.datagen.candidates import CandidateConfig, sample_candidates
from twin.datagen.gripper import AttemptConfig, Outcome
from twin.datagen.objects import ObjectPool, parse_pool
from twin.fidelity import Fidelity
from twin.datagen.scene import GenerationScene, Randomisation
from twin.datasets.jacquard import write_jacquard_view
from twin.grasp_geometry import TableGrasp, image_to_table_grasp
from twin.sim.clutter import SCENES as CLUTTER_SCENES

FORMAT_VERSION = 1


@dataclass(frozen=True)
class GenerationConfig:
    """Settings of one generation run (stored in ``run.json``)."""

    objects: str
    seed: int = 0
    primitive_fraction: float | None = None
    candidates: CandidateConfig = field(default_factory=CandidateConfig)
    attempt: AttemptConfig = field(default_factory=AttemptConfig)
    randomisation: Randomisation = field(default_factory=Randomisation)
    noise: bool = True
    confirm: int = 1                   # perturbed re-attempts a success must also pass
    confirm_position: float = 0.002    # m, std of the TCP shift (per horizontal axis)
    confirm_yaw_deg: float = 3.0       # deg, std of the yaw change
    distractors: bool = False          # the table's distractors and light (SceneConfig.distractors)
    scene: str = "isolated"            # "isolated" (one object), or a cluttered layout: "packed", "pile"
    objects_per_scene: int = 5         # objects of a cluttered scene
    fidelity: str = "baxter"           # the physics and camera of twin.fidelity's profile; data sets
                                       # written before the profiles existed read as "ideal"

    def to_dict(self) -> dict:
        d = asdict(self)
        d["format_version"] = FORMAT_VERSION
        if not self.distractors:
            del d["distractors"]       # a run without them keeps the run.json it had before them
        if self.scene == "isolated":   # and one of single objects the run.json it had before clutter
            del d["scene"], d["objects_per_scene"]
        return d

    @property
    def cluttered(self) -> bool:
        return self.scene != "isolated"

    @property
    def physics(self) -> Fidelity:
        """The fidelity profile the scenes are made and the labels tried with."""
        return Fidelity.named(self.fidelity)

    def scene_config(self) -> SceneConfig:
        """The twin's scene the run generates in."""
        return SceneConfig(distractors=self.distractors)

    @classmethod
    def from_dict(cls, d: dict) -> "GenerationConfig":
        d = dict(d)
        d.pop("format_version", None)
        return cls(objects=d["objects"], seed=d["seed"], primitive_fraction=d.get("primitive_fraction"),
                   candidates=CandidateConfig(**{k: tuple(v) if isinstance(v, list) else v
                                                 for k, v in d["candidates"].items()}),
                   attempt=AttemptConfig(**d["attempt"]),
                   randomisation=Randomisation(**{k: tuple(v) if isinstance(v, list) else v
                                                  for k, v in d["randomisation"].items()}),
                   noise=d.get("noise", True), confirm=d.get("confirm", 1), fidelity=d.get("fidelity", "ideal"),
                   confirm_position=d.get("confirm_position", 0.002),
                   confirm_yaw_deg=d.get("confirm_yaw_deg", 3.0), distractors=d.get("distractors", False),
                   scene=d.get("scene", "isolated"), objects_per_scene=d.get("objects_per_scene", 5))


def perturb(grasp: TableGrasp, rng: np.random.Generator, position: float, yaw_deg: float) -> TableGrasp:
    """``grasp`` with its TCP moved horizontally (std ``position``, m) and turned (std ``yaw_deg``)."""
    p = grasp.position.copy()
    p[:2] += rng.normal(0.0, position, 2)
    return dataclasses.replace(grasp, position=p, yaw=grasp.yaw + math.radians(rng.normal(0.0, yaw_deg)))


def scene_rng(seed: int, scene: int) -> np.random.Generator:
    """The generator of scene ``scene`` of a run with ``seed``."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(scene,)))


def object_order(pool: ObjectPool, seed: int) -> np.ndarray | None:
    """The run's shuffled order of random_urdf ids (each used once before any repeats)."""
    if not pool.random_urdf_ids:
        return None
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(2 ** 31,)))
    return rng.permutation(np.array(pool.random_urdf_ids))


def try_candidates(scene: GenerationScene, cands, stereo_depth: np.ndarray, intr, T_base_camera: np.ndarray,
                   gripper_cfg, rng: np.random.Generator, config: GenerationConfig,
                   target: str | None = None) -> tuple[list[dict], list]:
    """Try each candidate in ``scene`` (its gripper added) on the object ``target`` (default: the
    scene's first): the gripper pose from the rectangle and the noisy depth (the trial
    executive's rule), then the attempt; a success counts only if ``config.confirm`` perturbed
    copies succeed too.

    Returns:
        (one record per candidate: source, rectangle, outcome, TCP, ...; the successful rectangles)
    """
    attempts, good = [], []
    for cand in cands:
        entry = {"source": cand.source, "rect": cand.rect.to_jacquard_line()}
        if target is not None:
            entry["object"] = target
        try:
            tg = image_to_table_grasp(cand.rect, stereo_depth, intr, T_base_camera, scene.table_z)
        except ValueError:
            entry["outcome"] = "no_depth"
            attempts.append(entry)
            continue
        if tg.opening > gripper_cfg.gap_open + 1e-3 or tg.opening < gripper_cfg.gap_closed:
            entry["outcome"] = "opening_out_of_range"
            attempts.append(entry)
            continue
        outcome = scene.try_grasp(tg, target)
        entry.update(outcome=outcome.value, tcp=tg.position.tolist(), yaw=tg.yaw, opening_m=tg.opening)
        if outcome is Outcome.SUCCESS:
            # A label must survive the small errors of the trial (calibration, depth noise):
            # keep it only if perturbed copies of the grasp succeed too.
            for _ in range(config.confirm):
                again = scene.try_grasp(perturb(tg, rng, config.confirm_position, config.confirm_yaw_deg), target)
                entry.setdefault("confirm", []).append(again.value)
                if again is not Outcome.SUCCESS:
                    outcome = Outcome.SLIPPED
                    entry["outcome"] = "not_robust"
                    break
        attempts.append(entry)
        if outcome is Outcome.SUCCESS:
            good.append(cand.rect)
    return attempts, good


def _camera_meta(view) -> dict:
    """What a scene's meta file records of the camera that rendered ``view``."""
    return {"T_base_camera": _pose_dict(view.T_base_camera), "intrinsics": view.intrinsics.to_dict(),
            "crop_u0_v0_side": list(view.crop), "light_direction": list(view.light_direction), **view.meta}


def _pose_dict(T: np.ndarray) -> dict:
    from twin import transforms as tf

    pos, quat = tf.to_pos_quat(T)
    return {"position": pos.tolist(), "quaternion_xyzw": quat.tolist(), "matrix": T.tolist()}


def generate_scene(index: int, config: GenerationConfig, out_dir: Path, pool: ObjectPool | None = None,
                   order: np.ndarray | None = None, robot: RobotConfig | None = None) -> dict:
    """Generate scene ``index``: place, render, sample candidates, try them, write the files.

    Returns:
        The scene's manifest record (also stored in its meta file when it has grasps).
    """
    t0 = time.perf_counter()
    pool = pool or parse_pool(config.objects, config.primitive_fraction)
    if order is None:
        order = object_order(pool, config.seed)
    rng = scene_rng(config.seed, index)
    if config.cluttered:
        return generate_cluttered_scene(index, config, out_dir, pool, order, rng, t0, robot)
    obj = pool.sample(index, rng, order)
    scene = GenerationScene(obj, rng, robot=robot, scene=config.scene_config(), attempt=config.attempt,
                            fidelity=config.physics)
    record = {"scene": index, "object": obj.name, "grasps": 0, "attempts": 0}
    try:
        if not scene.place():
            record.update(status="unstable", seconds=time.perf_counter() - t0)
            return record
        view = scene.render(config.randomisation)
        if not config.noise:
            view.stereo_depth = view.depth.copy()
        T_base_object = scene.object_pose()
        gripper_cfg = scene.robot.arm().gripper
        cands = sample_candidates(view.depth, view.mask, view.intrinsics, view.T_base_camera, scene.table_z,
                                  gripper_cfg, rng, config.candidates)
        scene.add_gripper()
        attempts, good = try_candidates(scene, cands, view.stereo_depth, view.intrinsics, view.T_base_camera,
                                        gripper_cfg, rng, config)
        record.update(grasps=len(good), attempts=sum("tcp" in a for a in attempts), status="ok")
        meta = {
            **record,
            "format_version": FORMAT_VERSION,
            "seed": config.seed,
            "object_spec": obj.to_dict(),
            "T_base_object": _pose_dict(T_base_object),
            "rest_z": scene.rest_z,
            "table_z": scene.table_z,
            "camera": _camera_meta(view),
            "attempt_list": attempts,
        }
        if good:
            record.update(_write_scene(out_dir, index, obj.name, view, good, meta))
        record["seconds"] = time.perf_counter() - t0
        return record
    finally:
        scene.close()


#: Cluttered scenes: an object showing fewer pixels than this gets no candidates (too little of
#: it in view to aim at).
MIN_OBJECT_PIXELS = 30


def generate_cluttered_scene(index: int, config: GenerationConfig, out_dir: Path, pool: ObjectPool,
                             order: np.ndarray | None, rng: np.random.Generator, t0: float,
                             robot: RobotConfig | None = None) -> dict:
    """``generate_scene`` for a cluttered scene: ``config.objects_per_scene`` objects laid out as
    ``config.scene``, candidates sampled on each object's own pixels and tried among the others."""
    objs = pool.sample_many(index, config.objects_per_scene, rng, order)
    name = f"{config.scene}{index:06d}"
    scene = GenerationScene(objs, rng, robot=robot, scene=config.scene_config(), attempt=config.attempt,
                            fidelity=config.physics)
    record = {"scene": index, "object": name, "grasps": 0, "attempts": 0}
    try:
        try:
            names = scene.place_clutter(config.scene)
        except RuntimeError as exc:
            record.update(status="no_layout", error=str(exc), seconds=time.perf_counter() - t0)
            return record
        if not names:
            record.update(status="unstable", seconds=time.perf_counter() - t0)
            return record
        view = scene.render(config.randomisation)
        if not config.noise:
            view.stereo_depth = view.depth.copy()
        gripper_cfg = scene.robot.arm().gripper
        poses = {o.name: scene.object_pose(o.name) for o in scene.objs}    # at rest, as the image shows them
        scene.add_gripper()
        attempts, good, objects = [], [], []
        for i, o in enumerate(scene.objs):
            own = view.labels == i + 1
            found, pixels = [], int(own.sum())
            if pixels >= MIN_OBJECT_PIXELS:
                cands = sample_candidates(view.depth, own, view.intrinsics, view.T_base_camera, scene.table_z,
                                          gripper_cfg, rng, config.candidates)
                tried, found = try_candidates(scene, cands, view.stereo_depth, view.intrinsics, view.T_base_camera,
                                              gripper_cfg, rng, config, target=o.name)
                attempts += tried
                good += found
            objects.append({"name": o.name, "label": i + 1, "object_spec": o.to_dict(),
                            "T_base_object": _pose_dict(poses[o.name]), "rest_z": scene.rest_zs[o.name],
                            "pixels": pixels, "grasps": len(found)})
        record.update(grasps=len(good), attempts=sum("tcp" in a for a in attempts), status="ok",
                      objects=[o["name"] for o in objects], objects_placed=len(objs))
        meta = {
            **record,
            "format_version": FORMAT_VERSION,
            "seed": config.seed,
            "scene_kind": config.scene,
            "objects": objects,
            "table_z": scene.table_z,
            "camera": _camera_meta(view),
            "attempt_list": attempts,
        }
        if good:
            record.update(_write_scene(out_dir, index, name, view, good, meta))
        record["seconds"] = time.perf_counter() - t0
        return record
    finally:
        scene.close()


def scene_prefix(index: int, object_name: str) -> str:
    return f"{index:06d}_{object_name}"


def _write_scene(out_dir: Path, index: int, object_name: str, view, rects, meta) -> dict:
    folder = out_dir / object_name
    prefix = scene_prefix(index, object_name)
    tmp = out_dir / ".tmp" / f"{index:06d}"
    if tmp.exists():
        shutil.rmtree(tmp)      # left by a run stopped while writing this scene
    tmp.mkdir(parents=True)
    files = write_jacquard_view(tmp, prefix, view.rgb, view.depth, rects, stereo_depth=view.stereo_depth,
                                mask=view.mask)
    written = [files.rgb, files.perfect_depth, files.stereo_depth, files.mask, files.grasps]
    if "objects" in meta:
        labels = tmp / f"{prefix}_objects.png"
        if not cv2.imwrite(str(labels), view.labels):
            raise OSError(f"could not write {labels}")
        written.append(labels)
    meta_tmp = tmp / f"{prefix}_meta.json"
    meta_tmp.write_text(json.dumps(meta))
    folder.mkdir(parents=True, exist_ok=True)
    for p in written + [meta_tmp]:
        os.replace(p, folder / p.name)
    tmp.rmdir()
    return {"path": f"{object_name}/{prefix}"}


# ---------------------------------------------------------------------- the run
def _worker(args):
    index, config, out_dir = args
    try:
        return generate_scene(index, config, out_dir, _POOL, _ORDER, _ROBOT)
    except Exception as exc:  # a broken object must not stop a long run; it is logged and skipped
        return {"scene": index, "status": "error", "error": f"{type(exc).__name__}: {exc}", "grasps": 0,
                "attempts": 0}


# A worker's own state, set up once per worker process (pool, Ray actor): the object pool, the
# run's object order and the robot description.  Each scene gets a fresh physics client of its
# own (about 16 ms of a scene's 3-4 s), so that it depends on its seed alone, whichever worker
# makes it and whatever that worker made before.
def _lost(args, why: str) -> dict:
    """The manifest record of a scene whose Ray worker died every time it ran it: an error,
    made again by the next run (as a scene that raised is)."""
    return {"scene": args[0], "status": "error", "error": why, "grasps": 0, "attempts": 0}


_POOL: ObjectPool | None = None
_ORDER: np.ndarray | None = None
_ROBOT: RobotConfig | None = None


def _init_worker(config: GenerationConfig):
    global _POOL, _ORDER, _ROBOT
    _POOL = parse_pool(config.objects, config.primitive_fraction)
    _ORDER = object_order(_POOL, config.seed)
    _ROBOT = RobotConfig.from_yaml()


def machine_record() -> dict:
    """The machine and package versions a run ran with (``runs.jsonl``): a seed reproduces a run
    exactly on one machine, while another CPU's vectorised floating point can end a few physics
    attempts differently (``experiments/datagen/README.md``)."""
    import platform
    from importlib import metadata

    from twin.machine import cpu_model

    cpu = cpu_model(platform.processor() or platform.machine())
    versions = {}
    for name in ("numpy", "scipy", "pybullet", "opencv-python-headless"):
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    try:    # numpy's run-time SIMD dispatch: which kernels its float loops use
        from numpy._core._multiarray_umath import __cpu_features__ as features
        simd = sorted(k for k, on in features.items() if on and k.startswith(("AVX", "SSE", "FMA")))
    except ImportError:
        simd = None
    return {"cpu": cpu, "cpu_count": os.cpu_count(), "python": platform.python_version(),
            "platform": platform.platform(), "numpy_simd": simd, **versions}


def read_manifest(out_dir: Path) -> dict[int, dict]:
    """Finished scenes of a run folder: scene index -> manifest record (last one wins)."""
    path = Path(out_dir) / "manifest.jsonl"
    done = {}
    if path.is_file():
        for no, line in enumerate(path.read_text().splitlines(), 1):
            if not line.strip():
                continue
            try:
                r = json.loads(line)
            except json.JSONDecodeError:
                continue  # a line cut short by a crash: that scene is generated again
            done[int(r["scene"])] = r
    return done


def prepare_run(out_dir: Path, config: GenerationConfig) -> None:
    """Create ``out_dir`` with its ``run.json``, or check that an existing run used the same settings.

    Raises:
        ConfigError: the folder holds a run with other settings.
    """
    if out_dir.exists() and not out_dir.is_dir():
        raise ConfigError(f"--out {out_dir} is a file, not a folder")
    out_dir.mkdir(parents=True, exist_ok=True)
    run = out_dir / "run.json"
    mine = config.to_dict()
    if run.is_file():
        try:
            theirs = json.loads(run.read_text())
        except json.JSONDecodeError as exc:
            raise ConfigError(f"{run}: not a run description ({exc}); remove it to start this folder afresh") from None
        if theirs != json.loads(json.dumps(mine)):
            diff = sorted(k for k in set(mine) | set(theirs) if json.dumps(mine.get(k)) != json.dumps(theirs.get(k)))
            raise ConfigError(f"{run}: this folder holds a run with other settings ({', '.join(diff)}); "
                              "resume with the same --objects/--seed/options or use another --out")
    else:
        run.write_text(json.dumps(mine, indent=1))


def run(out_dir: str | Path, n_scenes: int, config: GenerationConfig, workers: int = 1,
        progress: bool = True, retry_errors: bool = True, ray: str | None = None) -> dict:
    """Generate scenes ``0 .. n_scenes-1`` into ``out_dir``, skipping finished ones: in
    ``workers`` processes, or as Ray tasks (``ray``: a ``--ray`` address; ``workers`` actors,
    0 for one per CPU of the cluster), each scene written by the worker that made it.

    Returns:
        A summary: scenes done this call, totals, scenes per minute.
    """
    out_dir = Path(out_dir).resolve()     # absolute: a cluster's workers start elsewhere
    # The pool is parsed here first: a bad --objects fails once, before the folder is set up,
    # rather than in every worker process.
    pool = parse_pool(config.objects, config.primitive_fraction)
    if config.cluttered:
        if config.scene not in CLUTTER_SCENES:
            raise ConfigError(f"unknown scene {config.scene!r}: known are isolated, {', '.join(CLUTTER_SCENES)}")
        pool.check_scene_size(config.objects_per_scene)
    prepare_run(out_dir, config)
    done = read_manifest(out_dir)
    todo = [i for i in range(n_scenes) if i not in done or (retry_errors and done[i].get("status") == "error")]
    t0 = time.time()
    new = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n_scenes, initial=n_scenes - len(todo), unit="scene", dynamic_ncols=True)
    tasks = [(i, config, out_dir) for i in todo]
    started = {}
    with open(out_dir / "manifest.jsonl", "a") as manifest, \
            contextlib.closing(cluster.imap(_worker, tasks, workers, _init_worker, (config,), ray=ray,
                                            shared=out_dir, on_start=started.update, lost=_lost)) as results:
        try:
            for r in results:
                manifest.write(json.dumps(r) + "\n")
                manifest.flush()
                new.append(r)
                if bar is not None:
                    g = sum(x["grasps"] for x in new)
                    bar.set_postfix(workers=started.get("workers"), grasps_per_scene=f"{g / len(new):.1f}",
                                    spm=f"{len(new) / max(time.time() - t0, 1e-9) * 60:.1f}")
                    bar.update(1)
        finally:
            if bar is not None:
                bar.close()
    minutes = (time.time() - t0) / 60
    all_done = read_manifest(out_dir)
    summary = {
        "time": time.strftime("%Y-%m-%d %H:%M:%S"), "workers": started.get("workers", workers),
        "backend": started.get("backend", "processes"), "nodes": started.get("nodes", 1), "requested_scenes": n_scenes,
        "scenes_this_run": len(new), "minutes": minutes,
        "scenes_per_minute": len(new) / minutes if minutes > 0 and new else 0.0,
        "grasps_this_run": sum(r["grasps"] for r in new),
        "attempts_this_run": sum(r["attempts"] for r in new),
        "total_scenes": len(all_done),
        "total_scenes_with_grasps": sum(1 for r in all_done.values() if r["grasps"] > 0),
        "total_grasps": sum(r["grasps"] for r in all_done.values()),
        "total_objects_with_grasps": len({r["object"] for r in all_done.values() if r["grasps"] > 0}),
        "errors_this_run": sum(1 for r in new if r.get("status") == "error"),
        "machine": machine_record(),
    }
    with open(out_dir / "runs.jsonl", "a") as f:
        f.write(json.dumps(summary) + "\n")
    return summary
