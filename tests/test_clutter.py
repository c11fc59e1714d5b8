"""Clutter removal: packed and piled rounds built the same way for a seed, the clutter judge's
outcomes, the round loop's stopping rules and resume, bad input, and one round end to end."""
import csv
import itertools
import json

import numpy as np
import pytest

from twin.config import ConfigError, SceneConfig
from twin.executive import AttemptResult, BaseGrasp
from twin.objects import load_object_set
from twin.outcomes import OUTCOMES, Outcome
from twin.sim import clutter
from twin.sim.stage import AttemptEffect, ClutterStage, round_rng
from twin.sim.world import World
from twin.trial import ClutterPlan, main, run_rounds


@pytest.fixture(scope="module")
def stage(setup_config):
    s = ClutterStage(setup_config, "packed")
    yield s
    s.close()


def specs_of(seed: int, n: int = 5):
    objects = load_object_set("set1")
    return [objects.objects[int(i)] for i in round_rng(seed, 0).choice(len(objects), n, replace=False)]


def poses(world: World) -> dict[str, np.ndarray]:
    return {n: world.object_pose(n) for n in world.objects}


@pytest.fixture
def worlds(setup_config):
    """Two fresh worlds (DIRECT)."""
    ws = [World(setup_config.robot, setup_config.scene) for _ in range(2)]
    yield ws
    for w in ws:
        w.close()


def build_twice(worlds, builder, seed: int):
    """Build round 0 of ``seed`` in each of the two worlds; the poses in each."""
    for w in worlds:
        builder(w, specs_of(seed), round_rng(seed, 0))
    return [poses(w) for w in worlds]


def closest(world: World, a: str, b: str, within: float) -> float:
    """m between objects ``a`` and ``b`` (negative: interpenetrating); ``within`` if farther."""
    pts = world.client.getClosestPoints(world.objects[a].body, world.objects[b].body, within)
    return min((p[8] for p in pts), default=within)


def touches(world: World, name: str, other: int) -> bool:
    return bool(world.client.getContactPoints(bodyA=world.objects[name].body, bodyB=other))


@pytest.mark.parametrize("seed", [0, 5])
def test_a_packed_round_is_the_same_for_a_seed_upright_close_and_apart(worlds, seed):
    first, second = build_twice(worlds, clutter.build_packed, seed)
    assert list(first) == list(second) and len(first) == 5
    for n in first:
        assert np.array_equal(first[n], second[n]), n
    w = worlds[1]
    assert w.objects_at_rest()
    names = list(w.objects)
    for a, b in itertools.combinations(names, 2):
        assert closest(w, a, b, 0.05) >= 0.002, f"{a} and {b} touch"
    for n in names:
        assert touches(w, n, w.table), f"{n} does not rest on the table"
        # upright: the orientation add_object gives, turned about z (within 8 degrees, as it settles)
        assert w.object_pose(n)[2, 2] > np.cos(np.radians(8)), n
        x, y = w.object_pose(n)[:2, 3]
        assert w.scene.object_x_range[0] <= x <= w.scene.object_x_range[1]
        assert w.scene.object_y_range[0] <= y <= w.scene.object_y_range[1]
    # close together: every object has a neighbour within the largest gap (and some slack for settling)
    for a in names:
        assert min(closest(w, a, b, 0.05) for b in names if b != a) <= clutter.PACK_GAP[1] + 0.003, a


def test_pack_keeps_every_gap_and_packs_close():
    fps = [clutter.Footprint((0.04, 0.015), (0.0, 0.0), 0.02)] * 3 + [clutter.Footprint((0.02, 0.02), (0.0, 0.0), 0.03)] * 2
    rects = clutter.pack(fps, (0.58, 0.78), (-0.34, -0.10), np.random.default_rng(3))
    for a, b in itertools.combinations(rects, 2):
        assert a.clear_of(b, clutter.PACK_GAP[0])
    for a in rects:
        assert any(not a.clear_of(b, clutter.PACK_GAP[1] + 0.001) for b in rects if b is not a)
        c = a.corners()
        assert c[:, 0].min() >= 0.58 and c[:, 0].max() <= 0.78 and c[:, 1].min() >= -0.34 and c[:, 1].max() <= -0.10


@pytest.mark.parametrize("seed", [0, 2])
def test_a_pile_round_is_the_same_for_a_seed_settles_on_the_table_and_its_box_goes(worlds, seed):
    w = worlds[1]
    bodies = w.client.getNumBodies()
    first, second = build_twice(worlds, clutter.build_pile, seed)
    assert w.client.getNumBodies() == bodies + 5, "the box's walls were not removed"
    assert list(first) == list(second) and len(first) == 5
    for n in first:
        assert np.array_equal(first[n], second[n]), n
    assert w.objects_at_rest()
    for a, b in itertools.combinations(w.objects, 2):
        assert closest(w, a, b, 0.01) > -0.003, f"{a} and {b} interpenetrate"
    bodies = [w.table] + [o.body for o in w.objects.values()]
    for n in w.objects:
        assert not clutter.off_table(w, n), n
        assert any(touches(w, n, b) for b in bodies if b != w.objects[n].body), f"{n} lies on nothing"
    # piled: objects lie against (or on) each other
    assert any(touches(w, a, w.objects[b].body) for a, b in itertools.combinations(w.objects, 2))


def test_fitting_rule_by_hand():
    """8 x 8 cm squares grown by half the largest gap (0.5 cm) all round cover 81 cm^2 each: two
    fit half of the 20 x 24 cm object region (240 cm^2), three do not.  Two layers in the 12 x 12 cm
    pile box (288 cm^2) take three 9 x 9 cm squares (243 cm^2), not four."""
    scene = SceneConfig()
    sq8 = clutter.Footprint((0.04, 0.04), (0.0, 0.0), 0.02)
    clutter.check_fits("packed", [sq8] * 3, 2, scene)
    with pytest.raises(ConfigError, match=r"--objects-per-round 3 does not fit a packed round.*243 cm\^2.*240 cm\^2"):
        clutter.check_fits("packed", [sq8] * 3, 3, scene)
    sq9 = clutter.Footprint((0.045, 0.045), (0.0, 0.0), 0.02)
    clutter.check_fits("pile", [sq9] * 4, 3, scene)
    with pytest.raises(ConfigError, match=r"--objects-per-round 4 does not fit a pile round.*324 cm\^2.*288 cm\^2"):
        clutter.check_fits("pile", [sq9] * 4, 4, scene)
    with pytest.raises(ConfigError, match="fits the 12 cm pile box in no orientation"):
        clutter.check_fits("pile", [clutter.Footprint((0.07, 0.07), (0.0, 0.0), 0.02)], 1, scene)
    # A set whose three largest do not go together but whose three smallest do: some rounds fit.
    sq4 = clutter.Footprint((0.02, 0.02), (0.0, 0.0), 0.02)
    mixed = [sq9, sq9, sq9, sq9, sq4, sq4, sq4]
    with pytest.raises(ConfigError):
        clutter.check_fits("pile", mixed, 4, scene)
    clutter.check_fits("pile", mixed, 4, scene, smallest=True)
    assert clutter.fits("pile", [sq9, sq9, sq4, sq4], scene) and not clutter.fits("pile", [sq9] * 4, scene)
    with pytest.raises(ConfigError, match="the 4 smallest footprints"):
        clutter.check_fits("pile", [sq9] * 5, 4, scene, smallest=True)


def test_a_round_that_does_not_fit_is_drawn_again():
    from twin.trial import round_objects

    objects = load_object_set("set1")
    big = {"jenga_block", "spice_jar"}
    rng = np.random.default_rng(0)
    for _ in range(20):
        drawn = round_objects(objects, 5, rng, lambda d: not big & {o.name for o in d})
        assert len({o.name for o in drawn}) == 5 and not big & {o.name for o in drawn}
    with pytest.raises(ConfigError, match="drawn in 100 tries fit the round"):
        round_objects(objects, 5, rng, lambda d: False)


class Fingers:
    """A driver as far as the judge asks: which object is between the fingers."""

    def __init__(self, name):
        self.name = name

    def held_object(self, arm):
        return self.name


def move(world: World, name: str, dxyz):
    c = world.client
    pos, quat = c.getBasePositionAndOrientation(world.objects[name].body)
    c.resetBasePositionAndOrientation(world.objects[name].body, (np.array(pos) + dxyz).tolist(), quat)


def test_the_clutter_judge_names_one_object_and_the_stage_removes_what_left_the_table(stage):
    rng = round_rng(11, 0)
    placed = stage.prepare_round(specs_of(11, 4), rng)
    w = stage.world
    a, b, c, d = placed
    # one object up and between the fingers: a success, named
    judge = stage.judge()
    move(w, a, [0, 0, 0.12])
    ok, why = judge.verify(Fingers(a), "right")
    assert ok and a in why
    move(w, a, [0.0, -1.0, -0.12])                     # dropped beside the table
    effect = stage.conclude(judge, AttemptResult(Outcome.SUCCESS))
    assert effect == AttemptEffect(a, [a], [a])
    assert a not in w.objects and sorted(stage.on_table()) == sorted([b, c, d])
    # two objects up: not a success, and both carried off are removed
    judge = stage.judge()
    move(w, b, [0, 0, 0.12])
    move(w, c, [0, 0, 0.15])
    ok, _ = judge.verify(Fingers(b), "right")
    assert not ok
    move(w, b, [0.0, -1.0, -0.12])
    move(w, c, [0.0, -1.0, -0.15])
    r = AttemptResult(Outcome.SLIPPED)
    effect = stage.conclude(judge, r)
    assert r.outcome is Outcome.MULTIPLE_OBJECTS and sorted(effect.held) == sorted([b, c])
    assert sorted(effect.removed) == sorted([b, c]) and stage.on_table() == [d]
    # nothing up, only the object the grasp went for pushed 3 cm: no disturbance of the scene
    judge = stage.judge()
    p = judge.start[d]
    move(w, d, [0.03, 0.0, 0.0])
    r = AttemptResult(Outcome.NO_CONTACT, grasp_base=BaseGrasp(float(p[0]), float(p[1]), float(p[2]), 0.0, 0.04, 0.0))
    effect = stage.conclude(judge, r)
    assert effect == AttemptEffect(d, [], []) and r.outcome is Outcome.NO_CONTACT
    assert stage.on_table() == [d]


def test_another_object_moved_is_disturbed(stage):
    placed = stage.prepare_round(specs_of(12, 2), round_rng(12, 0))
    w = stage.world
    target, other = placed
    judge = stage.judge()
    p = judge.start[target]
    move(w, other, [0.0, 0.03, 0.0])
    r = AttemptResult(Outcome.SLIPPED, grasp_base=BaseGrasp(float(p[0]), float(p[1]), float(p[2]), 0.0, 0.04, 0.0))
    effect = stage.conclude(judge, r)
    assert r.outcome is Outcome.DISTURBED and f"moved {other} 3.0 cm" in r.message
    assert effect == AttemptEffect(target, [], [])
    assert "multiple_objects" in OUTCOMES and "disturbed" in OUTCOMES


class ScriptedStage:
    """A clutter stage whose table holds names, and whose attempts go as the executive says."""

    def __init__(self):
        self.remaining, self.rounds_built = [], []

    def prepare_round(self, specs, rng):
        self.remaining = [s.name for s in specs]
        self.rounds_built.append(list(self.remaining))
        return list(self.remaining)

    def judge(self):
        return None

    def conclude(self, judge, result):
        if result.success:
            name = self.remaining.pop(0)
            return AttemptEffect(name, [name], [name])
        return AttemptEffect(None, [], [])

    def on_table(self):
        return list(self.remaining)


class ScriptedExecutive:
    """The executive's part the rounds use: attempts with scripted outcomes, and the memory of
    a round's failures (``remember_failure`` / ``forget``), recorded."""

    def __init__(self, outcomes):
        self.outcomes = iter(outcomes)
        self.calls = []

    def attempt(self, judge):
        return AttemptResult(next(self.outcomes))

    def remember_failure(self, result):
        self.calls.append(result.outcome.value)

    def forget(self):
        self.calls.append("forget")


def test_rounds_stop_on_a_clear_table_two_failures_or_n_plus_2_and_resume_reruns_a_broken_round(tmp_path):
    objects = load_object_set("set1")
    S, F = Outcome.SUCCESS, Outcome.NO_CONTACT
    plan = ClutterPlan("packed", 3, 3)
    stage, done, rounds = ScriptedStage(), [], []
    # round 0: clear after 3 successes and a failure between; round 1: two failures in a row;
    # round 2: S F S F S... clears with the 5th = N + 2
    script = [S, F, S, S] + [F, F] + [S, F, S, F, S]
    ex = ScriptedExecutive(script)
    report = run_rounds(ex, stage, objects, plan, 0, tmp_path, {}, done, rounds, False)
    # Each round starts with a clean memory, and every attempt is offered to it.
    assert ex.calls == (["forget"] + [o.value for o in script[:4]] + ["forget"] + [o.value for o in script[4:6]]
                        + ["forget"] + [o.value for o in script[6:]])
    assert [r["attempts"] for r in report["rounds"]] == [4, 2, 5]
    assert [r["cleared"] for r in report["rounds"]] == [1.0, 0.0, 1.0]
    assert report["cleared"] == pytest.approx(6 / 9) and report["grasp_success_rate"] == pytest.approx(6 / 11)
    assert all(r["finished"] for r in report["rounds"])
    for r in report["rounds"]:
        assert r["removed"] == sorted(r["objects"][:r["successes"]]) and len(set(r["objects"])) == 3
    saved = json.loads((tmp_path / "report.json").read_text())
    assert saved["rounds"] == report["rounds"]
    with open(tmp_path / "attempts.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["round"]) for r in rows] == [0] * 4 + [1] * 2 + [2] * 5
    # the same rounds again, interrupted after the first attempt of the third: resumed from its
    # report, that round is built again (the same objects) and run from its start, the finished
    # ones stay as they were
    broken = tmp_path / "broken"
    broken.mkdir()
    with pytest.raises(StopIteration):
        run_rounds(ScriptedExecutive(script[:7]), ScriptedStage(), objects, plan, 0, broken, {}, [], [], False)
    saved = json.loads((broken / "report.json").read_text())
    assert [r["finished"] for r in saved["rounds"]] == [True, True, False] and saved["n_attempts"] == 7
    again = ScriptedStage()
    previous = [{k: r[k] for k in ("round", "objects", "finished")} for r in saved["rounds"]]
    resumed = run_rounds(ScriptedExecutive(script[6:]), again, objects, plan, 0, broken, {}, saved["attempts"],
                         previous, False)
    assert again.rounds_built == [report["rounds"][2]["objects"]]
    assert resumed["rounds"] == report["rounds"]
    strip = [{k: v for k, v in a.items() if k != "timings_ms"} for a in resumed["attempts"]]
    assert strip == [{k: v for k, v in a.items() if k != "timings_ms"} for a in report["attempts"]]


def test_bad_clutter_input_exits_2_naming_the_value(tmp_path, capsys):
    out = ["--out", str(tmp_path / "run")]
    cases = [(["--scene", "heap"], "unknown --scene 'heap': known scenes are isolated, packed, pile"),
             (["--scene", "packed", "--rounds", "0"], "--rounds must be at least 1, got 0"),
             (["--scene", "pile", "--objects-per-round", "0"], "--objects-per-round must be at least 1, got 0"),
             (["--scene", "packed", "--objects-per-round", "12"],
              "--objects-per-round 12 is more than the 11 objects of the set 'set1'"),
             (["--rounds", "3"], "--rounds applies to the packed and pile scenes, not to --scene isolated"),
             (["--scene", "pile", "--trials-per-object", "2"], "--trials-per-object applies to --scene isolated")]
    jenga = load_object_set("set1").get("jenga_block")
    big = tmp_path / "big.yaml"
    big.write_text("name: big\nobjects:\n" + "".join(f"  - {{name: j{i}, urdf: {jenga.urdf}}}\n" for i in range(12)))
    cases.append((["--objects", str(big), "--scene", "packed", "--objects-per-round", "10"],
                  "--objects-per-round 10 does not fit a packed round"))
    for argv, message in cases:
        assert main(argv + out) == 2, argv
        assert message in capsys.readouterr().err, argv
    assert not (tmp_path / "run").exists(), "bad input must stop before anything runs"


@pytest.mark.slow       # minutes of the default run's 8: python -m pytest -m slow
def test_one_packed_round_end_to_end_keeps_its_books(tmp_path, capsys):
    """Three objects of set1 with the shipped model: whatever the success rate, the report's
    figures agree with its attempts, and what was carried off is never seen again."""
    out = tmp_path / "run"
    argv = ["--objects", "set1", "--scene", "packed", "--objects-per-round", "3", "--rounds", "1", "--seed", "0",
            "--no-overlays", "--out", str(out)]
    assert main(argv) == 0
    r = json.loads((out / "report.json").read_text())
    assert {"success_rate", "per_object", "outcomes", "attempts", "config", "n_attempts", "median_timings_ms",
            "grasp_success_rate", "cleared", "rounds"} <= set(r)
    (rnd,) = r["rounds"]
    attempts = r["attempts"]
    assert rnd["finished"] and len(rnd["objects"]) == len(set(rnd["objects"])) == 3
    assert 1 <= len(attempts) == r["n_attempts"] == rnd["attempts"] <= 3 + 2
    wins = sum(a["success"] for a in attempts)
    assert r["grasp_success_rate"] == rnd["grasp_success_rate"] == r["success_rate"] == wins / len(attempts)
    carried = [n for a in attempts for n in a["removed"] if n in a["held"]]
    assert sorted(carried) == rnd["removed"] and set(carried) <= set(rnd["objects"])
    assert r["cleared"] == rnd["cleared"] == len(rnd["removed"]) / 3
    gone = set()
    for a in attempts:
        assert a["round"] == 0 and a["outcome"] in OUTCOMES
        assert a["object"] not in gone and not set(a["held"]) & gone, "an object carried off was grasped again"
        assert a["success"] == (a["outcome"] == "success") and (len(a["held"]) == 1 if a["success"] else True)
        gone |= set(a["removed"])
    # the round ended by its rule: the table clear, two failures in a row, or N + 2 attempts
    assert (gone == set(rnd["objects"]) or (len(attempts) >= 2 and not any(a["success"] for a in attempts[-2:]))
            or len(attempts) == 3 + 2)
    per = r["per_object"]
    assert all(per[n]["placed"] == 1 and per[n]["removed"] == int(n in rnd["removed"]) for n in rnd["objects"])
    assert sum(o["attempts"] for o in per.values()) == len(attempts)
    with open(out / "attempts.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(attempts) and all(row["round"] == "0" for row in rows)
    assert (out / "summary.png").is_file()
    # resumed with the same settings the finished round is kept as it is; another scene is refused
    capsys.readouterr()
    assert main(argv + ["--resume"]) == 0
    assert json.loads((out / "report.json").read_text())["attempts"] == attempts
    assert main([a if a != "packed" else "pile" for a in argv] + ["--resume"]) == 2
    assert "scene 'packed', now 'pile'" in capsys.readouterr().err


def test_on_the_real_robot_the_operator_lays_out_the_round_and_names_what_was_carried_off(setup_config):
    from twin.trial import OperatorStage

    asked, answers = [], iter(["", "y", "duck", "lego_brick", "n"])

    def ask(prompt):
        asked.append(prompt)
        return next(answers)

    stage = OperatorStage(setup_config, scene="pile", ask=ask)
    specs = [load_object_set("set1").get(n) for n in ("lego_brick", "marker")]
    assert stage.prepare_round(specs, round_rng(0, 0)) == ["lego_brick", "marker"]
    assert "lego_brick, marker" in asked[0] and "in a pile" in asked[0]

    class Gripper:
        def gripper_is_holding(self, arm):
            return True

        def gripper_opening(self, arm):
            return 0.03

    judge = stage.judge()
    ok, _ = judge.verify(Gripper(), "right")
    assert ok
    # an answer that is not an object on the table is asked again
    effect = stage.conclude(judge, AttemptResult(Outcome.SUCCESS))
    assert effect == AttemptEffect("lego_brick", ["lego_brick"], ["lego_brick"]) and stage.on_table() == ["marker"]
    assert sum("Which object" in p for p in asked) == 2
    ok, _ = stage.judge().verify(Gripper(), "right")
    assert not ok
    assert stage.conclude(judge, AttemptResult(Outcome.SLIPPED)) == AttemptEffect(None, [], [])
    assert stage.on_table() == ["marker"]
    stage.close()
