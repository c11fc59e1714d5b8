"""Densify pass: more candidates tried on written scenes, the successes added to their grasp files
without touching the images, resumable without duplicates, and counted by the label check."""
from __future__ import annotations

import dataclasses
import hashlib
import json
import shutil

import pytest

from twin.datagen import densify
from twin.datagen.candidates import CandidateConfig
from twin.datagen.check import check
from twin.datagen.generate import GenerationConfig, read_manifest, run
from twin.datasets import make_source
from twin.datasets.jacquard import parse_jacquard_grasps
from twin.grasp_geometry import rectangle_pixels

TINY = GenerationConfig(objects="train", seed=3,
                        candidates=dataclasses.replace(CandidateConfig(), antipodal=5, random=1))
PASS = densify.DensifyConfig(seed=0, antipodal=8, random=1)


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    out = tmp_path_factory.mktemp("twin_dense")
    run(out, 2, TINY, workers=1, progress=False)
    return out


def _lines(out):
    return {r["path"]: (out / f"{r['path']}_grasps.txt").read_text().splitlines()
            for r in read_manifest(out).values() if r["grasps"] > 0}


def _digest(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_densify_adds_grasps_on_the_object_and_keeps_the_images(generated, tmp_path):
    out = tmp_path / "data"
    shutil.copytree(generated, out)
    before = _lines(out)
    images = {p: _digest(p) for p in out.rglob("*") if p.suffix in (".png", ".tiff") or p.name.endswith("_meta.json")}
    s = densify.run(out, PASS, workers=1, progress=False)
    after = _lines(out)
    assert s["scenes_this_run"] == len(before) and not s["errors"]
    assert s["attempts"] > 0 and s["added"] == sum(len(after[k]) - len(before[k]) for k in before)
    assert s["added"] > 0, "nine more candidates on each scene should find at least one more grasp"
    for k in before:
        assert after[k][:len(before[k])] == before[k], "existing labels must be kept, in order"
        assert len(set(after[k])) == len(after[k])
    assert {p: _digest(p) for p in images} == images
    # the loader reads the new rectangles, and they obey the label invariants
    src = make_source("twin", out, depth="stereo")
    for i in range(len(src)):
        smp = src.load(i)
        assert len(smp.rectangles) == len(after[src.files[i].name])
        h, w = smp.mask.shape
        for r in smp.rectangles:
            c = r.corners
            assert c[:, 0].min() >= 0 and c[:, 1].min() >= 0 and c[:, 0].max() <= w - 1 and c[:, 1].max() <= h - 1
            x, y = (int(round(v)) for v in r.center)
            assert smp.mask[y, x]
            rows, cols = rectangle_pixels(r, smp.mask.shape)
            assert smp.mask[rows, cols].any()
    passes = json.loads((out / "densify.json").read_text())
    assert passes == [{**dataclasses.asdict(PASS), "pass": PASS.key()}]
    # the label check samples from the files, so it can pick the added grasps
    summary = check(out, sample=10_000, workers=1, progress=False)
    assert summary["checked"] == summary["grasps_total"] == sum(len(v) for v in after.values())


def test_densify_resumes_and_is_deterministic(generated, tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    shutil.copytree(generated, a)
    shutil.copytree(generated, b)
    densify.run(a, PASS, workers=2, progress=False)          # two processes, same result
    first = densify.run(b, PASS, progress=False, limit=1)          # interrupted after one scene
    assert first["scenes_this_run"] == 1 and first["scenes_remaining"] == len(_lines(b)) - 1
    rest = densify.run(b, PASS, progress=False)
    assert rest["scenes_this_run"] == len(_lines(b)) - 1
    assert _lines(a) == _lines(b)
    again = densify.run(b, PASS, progress=False)                    # nothing left to do
    assert again["scenes_this_run"] == 0 and _lines(a) == _lines(b)
    # a scene done again after a crash (file replaced, log line lost) gains no duplicates
    log = b / "densify.jsonl"
    log.write_text("\n".join(log.read_text().splitlines()[:-1]) + "\n")
    redo = densify.run(b, PASS, progress=False)
    assert redo["scenes_this_run"] == 1 and redo["added"] == 0 and _lines(a) == _lines(b)
    # another seed is another pass
    other = densify.DensifyConfig(seed=1, antipodal=8, random=1)
    assert other.key() != PASS.key()


def test_densify_refuses_a_folder_that_is_not_a_run(tmp_path, capsys):
    assert densify.main(["--data", str(tmp_path), "--no-progress"]) == 2
    assert "run.json" in capsys.readouterr().err
    assert densify.main(["--data", str(tmp_path), "--antipodal", "0", "--random", "0"]) == 2
