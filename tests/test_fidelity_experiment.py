"""``experiments.fidelity``: its steps and commands, and the table aggregating each figure over
its seeds (from report files written here, not from runs)."""
from __future__ import annotations

import json

from experiments import fidelity as F
from experiments import headline as hl


def _attempt(ok: bool, first: bool, closes: int, outcome: str = "success") -> dict:
    return {"success": ok, "first_close_success": first, "outcome": outcome if ok else "slipped",
            "details": {"closes": closes}}


def _finished(out, name, report=None, mounts=None):
    folder = out / name
    folder.mkdir(parents=True)
    if report is not None:
        (folder / "report.json").write_text(json.dumps(report))
    if mounts is not None:
        (folder / "mounts.json").write_text(json.dumps(mounts))
    hl.write_record(folder, {"finished": True, "commands": [f"python -m twin.trial ... ({name})"],
                             "machine": {"cpu": "test"}, "commit": "abc", "wall_s": 10.0})


def test_the_plan_runs_each_profile_on_each_seed_with_its_setup_file():
    steps = F.plan(["baxter", "ideal"], ["set1", "mounts"], (100, 101), ablation=True)
    names = [s.name for s in steps]
    assert "baxter/set1/seed100" in names and "ideal/mounts/seed101" in names
    assert "baxter-without-wrench/set1/seed101" in names
    assert not any(n.startswith("baxter-without") and "/mounts/" in n for n in names)
    cmd = {s.name: s.commands[0] for s in steps}
    assert "configs/sim_ideal.yaml" in cmd["ideal/set1/seed100"].args
    assert ("--fidelity", "baxter-without-gripper") == tuple(cmd["baxter-without-gripper/set1/seed100"].args[2:4])
    assert cmd["baxter/mounts/seed101"].module == "twin.mounts" and "101" in cmd["baxter/mounts/seed101"].args
    pile = {s.name: s.commands[0] for s in F.plan(["baxter"], ["pile_validation"], (100,), ablation=True)}
    assert len(pile) == 1 + len(F.ITEMS)
    assert "validation_pool" in pile["baxter-without-arm/pile_validation/seed100"].args


def test_the_table_aggregates_the_seeds_and_says_which_targets_hold(tmp_path):
    _finished(tmp_path, "baxter/set1/seed100",
              {"attempts": [_attempt(True, True, 1), _attempt(True, False, 2), _attempt(False, False, 1)]})
    _finished(tmp_path, "baxter/set1/seed101", {"attempts": [_attempt(True, True, 1)]})
    _finished(tmp_path, "ideal/set1/seed100", {"attempts": [_attempt(True, True, 1)] * 4})
    _finished(tmp_path, "baxter/pile/seed100",
              {"attempts": [_attempt(True, True, 1), _attempt(False, False, 1)],
               "rounds": [{"objects": ["a", "b", "c"], "removed": ["a"]}]})
    _finished(tmp_path, "baxter/mounts/seed100", mounts={"mounts": {"0": {"successes": 3, "attempts": 3},
                                                                      "1": {"successes": 2, "attempts": 3}}})
    (tmp_path / "baxter/set1/seed102").mkdir(parents=True)       # planned, not run
    hl.write_record(tmp_path / "baxter/set1/seed102", {"finished": False})
    rows = {(r["figure"], r["profile"]): r for r in F.table(tmp_path, [], "python -m experiments.fidelity")}
    b = rows[("set1", "baxter")]
    assert b["seeds"] == ["100", "101"] and b["planned_seeds"] == 3
    assert b["numbers"]["successes"] == 3 and b["numbers"]["attempts"] == 4
    assert b["numbers"]["first_close_success_rate"] == 0.5 and b["numbers"]["closes_per_attempt"] == 1.25
    assert [t["met"] for t in b["targets"]] == [False, False]
    assert rows[("set1", "ideal")]["numbers"]["success_rate"] == 1.0 and "targets" not in rows[("set1", "ideal")]
    assert rows[("pile", "baxter")]["numbers"]["cleared"] == 1 / 3
    m = rows[("mounts", "baxter")]["numbers"]
    assert m["worst_mount"] == 2 / 3 and m["per_mount"] == {"0": [3, 3], "1": [2, 3]}
    text = (tmp_path / "README.md").read_text()
    assert "| set1 | baxter | 100,101 (of 3) | 3/4 (75 %)" in text and "NOT met" in text
    assert json.loads((tmp_path / "summary.json").read_text())


def test_the_quickstart_speed_pools_each_side_s_attempts_and_refuses_a_commit_it_cannot_find(capsys):
    from experiments import quickstart_speed as qs

    runs = [{"side": "base", "walls_ms": [1000.0, 2000.0, 3000.0]}, {"side": "here", "walls_ms": [2100.0]},
            {"side": "base", "walls_ms": [2000.0]}, {"side": "here", "walls_ms": [2300.0, 2200.0]}]
    s = qs.summary(runs)
    assert s["median_wall_ms"] == {"base": 2000.0, "here": 2200.0} and s["ratio"] == 1.1
    assert s["attempts"] == {"base": 4, "here": 3}
    assert "ratio" not in qs.summary(runs[:1])
    assert qs.main(["--base", "no-such-commit-anywhere"]) == 2
    assert "no-such-commit-anywhere" in capsys.readouterr().err
