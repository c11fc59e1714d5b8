"""Denser labels for generated scenes: try more candidates on scenes already written.

``python -m twin.datagen.densify --data DIR [--antipodal N] [--random M] [--seed S] [--workers W]
[--scenes SPEC] [--ray ADDRESS]``

A generated scene keeps only the grasps that its ~20 candidates found; a point of the object
grasped at another angle, or a second good spot, stays unlabelled, and the rectangle metric then
counts a network's good grasp there as a miss. Jacquard's labels are denser (about 40 distinct
grasps per view in its files). This pass rebuilds each scene from its files, as the label check
does (the object at its recorded pose in a fresh simulation, the camera from the meta file),
samples new candidates from the written perfect depth and mask with the generator's sampler, tries
them with the same attempt, confirmation and depth rule, and adds the successes to the scene's
``_grasps.txt``. The image files are not touched.  A cluttered scene is rebuilt with all its
objects; the pass's candidates are shared among the objects in view (``_objects.png``), each
sampled on its own pixels and tried among its neighbours.

Bookkeeping in DIR: ``densify.json`` lists the passes (settings; a pass is resumed by running the
same command again), ``densify.jsonl`` has one line per finished scene and pass (added grasps,
attempts, seconds), appended after the scene's grasp file was replaced. The new lines of a scene
are a deterministic function of (seed, pass settings, scene), and lines already in the file are not
written twice, so an interrupted pass can be resumed without duplicates. The label check
(``twin.datagen.check``) samples from the grasp files, so it covers the added grasps.

``--scenes`` restricts a pass to some scenes: scene numbers and ranges (``0-99,250``) or
``@FILE`` with one number per line (for example the test side of a split, to score a network on
dense labels without densifying its training scenes). A scene's new grasps do not depend on which
other scenes are densified, so the scenes done this way are the same as in a full pass.

``--ray ADDRESS`` runs the scenes as Ray tasks (``twin.cluster``; one worker per CPU of the cluster
unless ``--workers`` says); each worker rewrites its scenes' grasp files in DIR, which on a
cluster must be on a filesystem every node mounts at the same path (docs/cluster.md).
"""
from __future__ import annotations

import argparse
import contextlib
import dataclasses
import hashlib
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from twin import cluster
from twin.config import ConfigError, Intrinsics
from twin.datagen.candidates import sample_candidates
from twin.datagen.check import _attempt_config, run_fidelity
from twin.datagen.generate import MIN_OBJECT_PIXELS, GenerationConfig, read_manifest, try_candidates
from twin.datagen.scene import object_labels, rebuild_scene
from twin.datasets.io import read_depth, read_mask

__all__ = ["DensifyConfig", "densify_scene", "parse_scenes", "run", "main"]


@dataclasses.dataclass(frozen=True)
class DensifyConfig:
    """One densify pass: its seed and candidate counts (the rest of the candidate sampler and the
    confirmation are those of the generation run, from ``run.json``)."""

    seed: int = 0
    antipodal: int = 48
    random: int = 12

    def key(self) -> int:
        """A stable number for this pass's random streams."""
        h = hashlib.sha256(json.dumps(dataclasses.asdict(self), sort_keys=True).encode()).digest()
        return int.from_bytes(h[:4], "little")


def _generation_config(data_dir: Path) -> GenerationConfig:
    path = data_dir / "run.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: not a folder written by python -m twin.datagen")
    return GenerationConfig.from_dict(json.loads(path.read_text()))


def parse_scenes(spec: str) -> list[int]:
    """Scene numbers of a ``--scenes`` value: ``"0-99,250"`` (ranges inclusive) or ``"@FILE"``
    (one number per line; blank lines and ``#`` comments ignored). Sorted, without repeats.

    Raises:
        ValueError: naming the part (and the file) that is not a scene number or range.
    """
    if spec.startswith("@"):
        path = Path(spec[1:])
        try:
            text = path.read_text()
        except OSError as exc:
            raise ValueError(f"--scenes {spec}: cannot read {path}: {exc.strerror or exc}") from exc
        parts = [(f"{path}:{i}", ln.split("#")[0].strip()) for i, ln in enumerate(text.splitlines(), 1)]
        parts = [(where, p) for where, p in parts if p]
    else:
        parts = [(f"--scenes {spec!r}", p.strip()) for p in spec.split(",")]
    scenes: set[int] = set()
    for where, part in parts:
        lo, sep, hi = part.partition("-")
        try:
            a = int(lo)
            b = int(hi) if sep else a
        except ValueError:
            raise ValueError(f"{where}: {part!r} is not a scene number or a range A-B") from None
        if a < 0 or b < a:
            raise ValueError(f"{where}: {part!r} is not a scene number or a range A-B with 0 <= A <= B")
        scenes.update(range(a, b + 1))
    if not scenes:
        raise ValueError(f"--scenes {spec!r}: no scenes given")
    return sorted(scenes)


def _grasp_lines(path: Path) -> list[str]:
    return [ln.strip() for ln in path.read_text(encoding="ascii").splitlines() if ln.strip()]


def densify_scene(data_dir: Path, record: dict, config: DensifyConfig, gen: GenerationConfig) -> dict:
    """Try ``config``'s candidates on one written scene and add its new successes to the scene's
    grasp file (atomically). Returns the scene's ``densify.jsonl`` record."""
    t0 = time.perf_counter()
    base = data_dir / record["path"]
    meta = json.loads(Path(f"{base}_meta.json").read_text())
    depth = read_depth(f"{base}_perfect_depth.tiff")
    stereo = read_depth(f"{base}_stereo_depth.tiff")
    mask = read_mask(f"{base}_mask.png")
    cam = meta["camera"]
    intr = Intrinsics(**cam["intrinsics"])
    T_base_camera = np.array(cam["T_base_camera"]["matrix"])
    rng = np.random.default_rng(np.random.SeedSequence(config.seed, spawn_key=(int(record["scene"]), config.key())))
    labels = object_labels(str(base), meta)
    scene = rebuild_scene(meta, rng, attempt=_attempt_config(str(data_dir)), fidelity=run_fidelity(str(data_dir)))
    try:
        gripper_cfg = scene.robot.arm().gripper
        scene.add_gripper()
        if labels is None:
            candidates = dataclasses.replace(gen.candidates, antipodal=config.antipodal, random=config.random)
            cands = sample_candidates(depth, mask, intr, T_base_camera, scene.table_z, gripper_cfg, rng, candidates)
            attempts, good = try_candidates(scene, cands, stereo, intr, T_base_camera, gripper_cfg, rng, gen)
        else:
            # A cluttered scene: the pass's candidates shared among the objects in view, each
            # sampled on its own pixels and tried among its neighbours.
            objs = [(i, o) for i, o in enumerate(meta["objects"]) if (labels == i + 1).sum() >= MIN_OBJECT_PIXELS]
            share = max(len(objs), 1)
            candidates = dataclasses.replace(gen.candidates, antipodal=-(-config.antipodal // share),
                                             random=-(-config.random // share))
            cands, attempts, good = [], [], []
            for i, o in objs:
                own = sample_candidates(depth, labels == i + 1, intr, T_base_camera, scene.table_z, gripper_cfg,
                                        rng, candidates)
                tried, found = try_candidates(scene, own, stereo, intr, T_base_camera, gripper_cfg, rng, gen,
                                              target=o["name"])
                cands += own
                attempts += tried
                good += found
    finally:
        scene.close()
    grasps = Path(f"{base}_grasps.txt")
    old = _grasp_lines(grasps)
    seen = set(old)
    new = [line for line in (r.to_jacquard_line() for r in good) if line not in seen]
    if new:
        tmp = grasps.with_name(grasps.name + ".tmp")
        tmp.write_text("".join(f"{ln}\n" for ln in old + new), encoding="ascii")
        os.replace(tmp, grasps)
    return {"scene": int(record["scene"]), "path": record["path"], "pass": config.key(),
            "added": len(new), "grasps": len(old) + len(new),
            "attempts": sum("tcp" in a for a in attempts), "candidates": len(cands),
            "seconds": time.perf_counter() - t0}


def read_done(data_dir: Path, config: DensifyConfig) -> set[int]:
    """Scenes already densified by this pass."""
    path = Path(data_dir) / "densify.jsonl"
    done = set()
    if path.is_file():
        for line in path.read_text().splitlines():
            try:
                r = json.loads(line)
            except json.JSONDecodeError:
                continue            # a line cut short by a crash: that scene is done again
            if r.get("pass") == config.key():
                done.add(int(r["scene"]))
    return done


def _register_pass(data_dir: Path, config: DensifyConfig) -> None:
    path = data_dir / "densify.json"
    passes = json.loads(path.read_text()) if path.is_file() else []
    entry = {**dataclasses.asdict(config), "pass": config.key()}
    if entry not in passes:
        passes.append(entry)
        path.write_text(json.dumps(passes, indent=1))


_STATE: dict = {}


def _init(data_dir: Path, config: DensifyConfig, gen: GenerationConfig) -> None:
    _STATE.update(data_dir=data_dir, config=config, gen=gen)


def _work(record: dict) -> dict:
    try:
        return densify_scene(_STATE["data_dir"], record, _STATE["config"], _STATE["gen"])
    except Exception as exc:   # one broken scene must not stop the pass; it is logged and retried next run
        return {"scene": int(record["scene"]), "path": record.get("path"), "pass": _STATE["config"].key(),
                "status": "error", "error": f"{type(exc).__name__}: {exc}", "added": 0}


def _lost(record: dict, why: str) -> dict:
    """A scene whose Ray worker died every time it ran it: an error, done again next run."""
    return {"scene": int(record["scene"]), "path": record.get("path"), "status": "error", "error": why, "added": 0}


def run(data_dir: str | os.PathLike, config: DensifyConfig, workers: int = 1, progress: bool = True,
        limit: int | None = None, scenes: list[int] | None = None, ray: str | None = None) -> dict:
    """Densify every written scene of ``data_dir`` not yet done by this pass (at most ``limit``;
    only those in ``scenes`` if given), in ``workers`` processes or on Ray (``ray``, a
    ``--ray`` address; ``workers`` actors there, 0 for one per CPU).

    Raises:
        FileNotFoundError: no written scenes.
        KeyError: a scene of ``scenes`` that the manifest does not have with written files.

    Returns:
        A summary: scenes this run, grasps added, attempts, scenes per minute, grasps per scene.
    """
    data_dir = Path(data_dir).resolve()     # absolute: a cluster's workers start elsewhere
    gen = _generation_config(data_dir)
    records = [r for _, r in sorted(read_manifest(data_dir).items()) if r.get("grasps", 0) > 0 and "path" in r]
    if not records:
        raise FileNotFoundError(f"{data_dir / 'manifest.jsonl'}: no scenes with written files")
    if scenes is not None:
        written = {int(r["scene"]) for r in records}
        missing = [i for i in scenes if i not in written]
        if missing:
            shown = ", ".join(map(str, missing[:10])) + (", ..." if len(missing) > 10 else "")
            raise KeyError(f"{data_dir / 'manifest.jsonl'}: {len(missing)} of the --scenes have no written "
                           f"files (not generated, or no grasp found): {shown}")
        wanted = set(scenes)
        records = [r for r in records if int(r["scene"]) in wanted]
    _register_pass(data_dir, config)
    done = read_done(data_dir, config)
    remaining = [r for r in records if int(r["scene"]) not in done]
    todo = remaining[:limit]
    t0 = time.time()
    new = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(records), initial=len(records) - len(remaining), unit="scene", dynamic_ncols=True)
    with open(data_dir / "densify.jsonl", "a") as log, \
            contextlib.closing(cluster.imap(_work, todo, workers, _init, (data_dir, config, gen), ray=ray,
                                            shared=data_dir, lost=_lost)) as results:
        try:
            for r in results:
                if r.get("status") != "error":
                    log.write(json.dumps(r) + "\n")
                    log.flush()
                new.append(r)
                if bar is not None:
                    bar.set_postfix(added_per_scene=f"{sum(x['added'] for x in new) / len(new):.1f}")
                    bar.update(1)
        finally:
            if bar is not None:
                bar.close()
    minutes = (time.time() - t0) / 60
    ok = [r for r in new if r.get("status") != "error"]
    return {"data": str(data_dir), "pass": {**dataclasses.asdict(config), "key": config.key()},
            "scenes_this_run": len(ok), "errors": [r for r in new if r.get("status") == "error"],
            "added": sum(r["added"] for r in ok), "attempts": sum(r["attempts"] for r in ok),
            "minutes": minutes, "scenes_per_minute": len(ok) / minutes if minutes > 0 and ok else 0.0,
            "grasps_per_scene_after": float(np.mean([r["grasps"] for r in ok])) if ok else 0.0,
            "scenes_remaining": len(remaining) - len(ok)}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m twin.datagen.densify", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    p.add_argument("--data", required=True, help="a folder written by python -m twin.datagen")
    p.add_argument("--antipodal", type=int, default=DensifyConfig.antipodal, help="antipodal candidates per scene")
    p.add_argument("--random", type=int, default=DensifyConfig.random, help="random candidates per scene")
    p.add_argument("--seed", type=int, default=0, help="the pass's seed (another seed = another pass)")
    p.add_argument("--workers", type=int, default=None,
                   help="parallel processes (default 1); with --ray, Ray workers (default one per CPU of the cluster)")
    p.add_argument("--limit", type=int, default=None, help="at most this many scenes this run")
    p.add_argument("--scenes", default=None, metavar="SPEC",
                   help="only these scenes: numbers and ranges (0-99,250) or @FILE, one number per line")
    p.add_argument("--no-progress", action="store_true")
    cluster.add_ray_argument(p, "the scenes")
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    problem = cluster.ray_problem(args.ray)
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    if args.workers is not None and args.workers < 1:
        print(f"error: --workers must be >= 1, got {args.workers}", file=sys.stderr)
        return 2
    if args.antipodal < 0 or args.random < 0 or args.antipodal + args.random == 0:
        print("error: --antipodal and --random must be >= 0 and not both 0", file=sys.stderr)
        return 2
    if args.limit is not None and args.limit < 1:
        print(f"error: --limit must be >= 1, got {args.limit}", file=sys.stderr)
        return 2
    cfg = DensifyConfig(seed=args.seed, antipodal=args.antipodal, random=args.random)
    try:
        scenes = None if args.scenes is None else parse_scenes(args.scenes)
        s = run(args.data, cfg, workers=args.workers or (0 if args.ray else 1), progress=not args.no_progress,
                limit=args.limit, scenes=scenes, ray=args.ray)
    except KeyError as exc:     # str(KeyError) quotes its message
        print(f"error: {exc.args[0]}", file=sys.stderr)
        return 2
    except (FileNotFoundError, ConfigError, ValueError, json.JSONDecodeError, cluster.ClusterError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{s['scenes_this_run']} scenes in {s['minutes']:.2f} min: {s['scenes_per_minute']:.1f} scenes/minute; "
          f"{s['added']} grasps added from {s['attempts']} attempts; {s['grasps_per_scene_after']:.1f} grasps "
          f"per scene now; {s['scenes_remaining']} scenes left")
    for e in s["errors"]:
        print(f"  scene {e['scene']} ({e['path']}): {e['error']}", file=sys.stderr)
    return 1 if s["errors"] else 0


if __name__ == "__main__":
    sys.exit(main())
