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


@pytest.mark.slow
def test_densify_a_subset_of_scenes_matches_the_full_pass(generated, tmp_path):
    full, part = tmp_path / "full", tmp_path / "part"
    shutil.copytree(generated, full)
    shutil.copytree(generated, part)
    before = _lines(part)
    written = sorted(int(r["scene"]) for r in read_manifest(part).values() if r["grasps"] > 0)
    assert written, "the tiny run should write at least one scene"
    pick = written[-1]
    path = read_manifest(part)[pick]["path"]
    densify.run(full, PASS, progress=False)
    listing = tmp_path / "scenes.txt"
    listing.write_text(f"# the scene to densify\n{pick}\n")
    assert densify.main(["--data", str(part), "--scenes", f"@{listing}", "--no-progress", "--seed", "0",
                         "--antipodal", str(PASS.antipodal), "--random", str(PASS.random)]) == 0
    after = _lines(part)
    assert after[path] == _lines(full)[path], "a scene densified alone gets the full pass's grasps"
    assert {k: v for k, v in after.items() if k != path} == {k: v for k, v in before.items() if k != path}
    # a full pass afterwards does only the rest, and ends where the full pass ended
    rest = densify.run(part, PASS, progress=False)
    assert rest["scenes_this_run"] == len(written) - 1
    assert _lines(part) == _lines(full)


def test_densify_scenes_option_errors_name_the_bad_part(generated, tmp_path, capsys):
    assert densify.parse_scenes("3, 0-2,2") == [0, 1, 2, 3]
    for bad, word in (("1-x", "'1-x'"), ("5-2", "'5-2'"), ("", "''"), ("-1", "'-1'")):
        with pytest.raises(ValueError, match=word):
            densify.parse_scenes(bad)
    listing = tmp_path / "scenes.txt"
    listing.write_text("0\nseven\n")
    with pytest.raises(ValueError, match=r"scenes\.txt:2: 'seven'"):
        densify.parse_scenes(f"@{listing}")
    listing.write_text("# nothing yet\n\n")
    with pytest.raises(ValueError, match="no scenes"):
        densify.parse_scenes(f"@{listing}")
    with pytest.raises(ValueError, match="cannot read"):
        densify.parse_scenes(f"@{tmp_path / 'absent.txt'}")
    out = tmp_path / "data"
    shutil.copytree(generated, out)
    assert densify.main(["--data", str(out), "--scenes", "999", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "manifest.jsonl" in err and "999" in err and "no written files" in err
    assert not (out / "densify.jsonl").exists(), "a refused run must not start a pass"
