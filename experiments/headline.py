"""The figures the README quotes, run as one command and written as artifacts.

    python -m experiments.headline [--quick] [--only STEP[,STEP]] [--out DIR] [--force]
    python -m experiments.headline --list            # the steps and their commands
    python -m experiments.headline --dry-run         # what a run would do: skip, resume or run
    python -m experiments.headline --table-only      # rebuild the table from the step records

Each step is one figure, made by the project's own command lines run as child processes
(``sys.executable -m twin.trial|twin.mounts|twin.evaluate|twin.bench|twin.faults``, from the
repository root): the isolated set1 trial, clutter removal packed and in a pile (set1 and the
validation pool), the three camera-mount sweeps, the rectangle-metric accuracy of both shipped
checkpoints, ``twin.bench`` and ``twin.faults``.  A step writes into ``OUT/<step>/``: what its
command writes (the trial's ``report.json``, the sweep's ``mounts.json``, ``twin.evaluate``'s,
``twin.bench``'s and ``twin.faults``' ``--json`` output), its log (``log.txt``) and ``step.json``:
the commands, their commit-independent settings, the exit codes, the machine, the commit, the
date and the wall time.

A step is skipped when its ``step.json`` says it finished with the same settings and its result
files are there (``--force`` runs it again from scratch); a step that was interrupted with the
same settings is resumed (the trials and sweeps with their own ``--resume``; the others run
again); a step whose settings changed starts again from scratch.  After the steps, the table is
written: ``OUT/README.md`` (generated, one row per figure with its value, seeds, command,
machine, commit, date and wall time, and the trials' median stage timings) and
``OUT/summary.json`` (the same as data).

The accuracy steps need held-out data that is not committed: they generate it first with the
documented commands and seeds (``experiments/datagen/generate_all.sh``: ``data/twin_val`` with
``--seed 1``, the first 150 scenes of ``twin_heldout`` with ``--seed 2``, each densified with
``--seed 0`` in a hard-linked ``*_dense`` copy), under ``data/``; data already there is reused
(the generator and the densify pass resume, so a finished folder costs a check).

``--quick`` runs a tiny version of every step for tests and a fast look (two set1 objects once,
one clutter round of two objects, two mounts of two objects, four generated scenes per accuracy
set without densifying, the bench's inference section only, faults in the twin only) into
``experiments/results/headline-quick/`` (git ignores it; its data under ``data/headline-quick/``).
Its figures measure nothing: they check that the chain runs.

Exit status: 0 every selected step finished, 1 one failed (the others still ran and are in the
table), 2 bad usage, 130 interrupted (run the same command again to resume).
"""
from __future__ import annotations

import argparse
import datetime as dt
import functools
import json
import os
import shutil
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

from experiments import avx2_only

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT = ROOT / "experiments" / "results" / "headline"
QUICK_OUT = ROOT / "experiments" / "results" / "headline-quick"
#: The file each step keeps its record in, and the generated table's files.
RECORD = "step.json"
TABLE = "README.md"
SUMMARY = "summary.json"
LOG = "log.txt"
#: The placeholder for a step's own folder in its commands' arguments.
OUT = "{out}"
#: The data generator's workers (fixed, so the settings do not depend on the machine; the data
#: does not depend on them either).
DATAGEN_WORKERS = "2"
#: The stage timings of a trial's attempts (``timings_ms``) whose medians the table shows: the
#: trial summary's (``twin.executive.REPORTED_TIMINGS``, not imported: it would load torch and
#: pybullet with this module).
STAGES = ("capture", "perception", "self_mask", "planning", "execution", "wall")


# ------------------------------------------------------------------------------------ the steps
@dataclass(frozen=True)
class Command:
    """One child process: ``python -m MODULE ARGS`` from the repository root.

    ``stdout``: the file (in the step's folder) that takes its standard output, a JSON document
    (otherwise standard output goes to the log).  ``resume``: the flag that continues its own
    interrupted run.  ``ok``: the exit codes that mean it ran (``twin.faults`` exits 1 when a
    check fails, which is a result, not a crash).  ``absolute``: give it the step's folder as an
    absolute path (``twin.mounts`` writes each mount's transform file into its setup file as
    the path it was given, which a relative ``--out`` makes relative to the setup file's folder,
    so the mount's trial does not find it).
    """

    module: str
    args: tuple[str, ...]
    stdout: Optional[str] = None
    resume: Optional[str] = None
    ok: tuple[int, ...] = (0,)
    absolute: bool = False

    def argv(self, folder: str) -> list[str]:
        if self.absolute:
            folder = str((ROOT / folder).resolve())
        return [self.module, *(a.replace(OUT, folder) for a in self.args)]

    def shown(self, folder: str) -> str:
        """As a user types it (relative to the repository root)."""
        return " ".join(["python -m", *self.argv(folder)]) + (f" > {folder}/{self.stdout}" if self.stdout else "")

    def settings(self) -> list[str]:
        return [self.module, *self.args] + ([f"> {self.stdout}"] if self.stdout else [])


@dataclass(frozen=True)
class Dataset:
    """Held-out twin data an accuracy step scores on, generated when missing: ``twin.datagen
    GENERATE --out SOURCE``, then (``densify``) a hard-linked copy ``PATH`` densified by
    ``twin.datagen.densify``; without ``densify`` the data is ``SOURCE`` itself."""

    path: str
    source: str
    generate: tuple[str, ...]
    densify: Optional[tuple[str, ...]] = None

    def commands(self) -> list[Command]:
        out = [Command("twin.datagen", (*self.generate, "--out", self.source, "--workers", DATAGEN_WORKERS,
                                        "--no-progress"))]
        if self.densify is not None:
            out.append(Command("twin.datagen.densify", ("--data", self.path, *self.densify, "--workers",
                                                        DATAGEN_WORKERS, "--no-progress")))
        return out


@dataclass(frozen=True)
class Step:
    """One figure: its commands, the files that hold its result, and how to read them.

    ``kind``: ``isolated`` or ``clutter`` (a ``twin.trial`` report), ``mounts`` (a sweep's
    ``mounts.json``), ``accuracy`` (two ``twin.evaluate --json`` outputs: object-wise and
    image-wise), ``bench`` or ``faults``.  ``extra``: not in the default run (``--only`` it).
    """

    name: str
    what: str
    kind: str
    commands: tuple[Command, ...]
    result: tuple[str, ...]
    seeds: str
    data: tuple[Dataset, ...] = ()
    extra: bool = False

    def settings(self) -> dict:
        """What decides the figure, without the commit or the machine: the commands (with the
        step's folder as ``{out}``) and the data commands."""
        return {"commands": [c.settings() for c in self.commands],
                "data": [c.settings() for d in self.data for c in d.commands()]}


def objects_quick_path(out: Path) -> Path:
    return out / "objects_quick.yaml"


def write_objects_quick(out: Path) -> Path:
    """A two-object set (set1's first two, by their set1 entries) for the quick steps."""
    import yaml

    src = ROOT / "objects" / "set1.yaml"
    d = yaml.safe_load(src.read_text())
    entries = []
    for e in d["objects"][:2]:
        e = dict(e)
        if not e["urdf"].startswith("pybullet_data/") and not Path(e["urdf"]).is_absolute():
            e["urdf"] = str((src.parent / e["urdf"]).resolve())
        entries.append(e)
    path = objects_quick_path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = ("# Written by python -m experiments.headline --quick: the first two objects of objects/set1.yaml.\n"
            + yaml.safe_dump({"name": "set1-quick", "objects": entries}, sort_keys=False))
    if not path.is_file() or path.read_text() != text:
        path.write_text(text)
    return path


def _rel(path: Path) -> str:
    """``path`` relative to the repository root where it is inside it."""
    path = Path(os.path.abspath(path))
    try:
        return str(path.relative_to(ROOT))
    except ValueError:
        return str(path)


def steps(quick: bool = False, objects_quick: Optional[str] = None) -> list[Step]:
    """Every step, the default ones first; ``quick``: their tiny versions (``objects_quick``: the
    two-object set file those use)."""
    def trial(*a: str) -> Command:
        return Command("twin.trial", (*a, "--no-overlays", "--out", OUT), resume="--resume")

    def sweep(*a: str) -> Command:
        return Command("twin.mounts", (*a, "--no-overlays", "--out", OUT), resume="--resume", absolute=True)

    if quick:
        small = objects_quick or "objects/set1.yaml"
        isolated = ("--objects", small, "--trials-per-object", "1", "--seed", "0")
        rounds = ("--objects-per-round", "2", "--rounds", "1", "--seed", "0")
        sweep_size = ("--objects", small, "--trials-per-object", "1", "--seed", "7", "--only", "0", "1")
        val = Dataset("data/headline-quick/twin_val", "data/headline-quick/twin_val",
                      ("--objects", "validation", "--scenes", "4", "--seed", "1"))
        held = Dataset("data/headline-quick/twin_heldout", "data/headline-quick/twin_heldout",
                       ("--objects", "train", "--scenes", "4", "--seed", "2"))
        bench = ("--sections", "inference", "--runs", "30", "--json")
        faults = ("--where", "twin", "--json")
        tag = " [quick: {}]"
        sizes = {"set1": "2 set1 objects x 1", "clutter": "1 round of 2", "mounts": "mounts 0-1, 2 objects x 1",
                 "accuracy": "4 scenes each, generator's labels", "bench": "inference only, 30 runs",
                 "faults": "twin only"}
    else:
        isolated = ("--objects", "set1", "--seed", "0")
        rounds = ("--rounds", "20", "--seed", "0")
        sweep_size = ("--seed", "7")
        val = Dataset("data/twin_val_dense", "data/twin_val",
                      ("--objects", "validation", "--scenes", "200", "--seed", "1"), ("--seed", "0"))
        held = Dataset("data/twin_heldout150_dense", "data/twin_heldout150",
                       ("--objects", "train", "--scenes", "150", "--seed", "2"), ("--seed", "0"))
        bench = ("--json",)
        faults = ("--json",)
        tag = ""
        sizes = {}

    def what(text: str, size: str) -> str:
        return text + (tag.format(sizes[size]) if quick else "")

    def accuracy(name: str, ckpt: str, label: str) -> Step:
        def evaluate(d: Dataset, f: str) -> Command:
            return Command("twin.evaluate", ("--checkpoint", ckpt, "--dataset", "twin", "--path", d.path, "--all",
                                             "--json"), stdout=f)

        return Step(name, what(f"rectangle-metric accuracy of `{ckpt}` ({label}): object-wise "
                               f"(`{val.path}`, unseen objects 800-899) / image-wise (`{held.path}`, new scenes "
                               "of training objects)", "accuracy"),
                    "accuracy", (evaluate(val, "objectwise.json"), evaluate(held, "imagewise.json")),
                    ("objectwise.json", "imagewise.json"),
                    "data: validation --seed 1, held-out --seed 2" + (", densify --seed 0" if not quick else ""),
                    data=(val, held))

    out = [
        Step("set1", what("set1 alone: each object placed anew, 5 attempts per object (the default model)", "set1"),
             "isolated", (trial(*isolated),), ("report.json",), "--seed 0"),
        Step("packed", what("clutter removal, set1 packed: 20 rounds of 5 objects", "clutter"), "clutter",
             (trial("--objects", "set1", "--scene", "packed", *rounds),), ("report.json",), "--seed 0"),
        Step("pile", what("clutter removal, set1 in a pile: 20 rounds of 5 objects", "clutter"), "clutter",
             (trial("--objects", "set1", "--scene", "pile", *rounds),), ("report.json",), "--seed 0"),
        Step("pile_validation", what("clutter removal, the validation pool's unseen shapes in a pile: 20 rounds of 5",
                                     "clutter"), "clutter",
             (trial("--objects", "validation_pool", "--scene", "pile", *rounds),), ("report.json",), "--seed 0"),
        Step("mounts", what("camera moved: the design mount and 8 moved ones (up to 6 cm, 6°), set1 x 3 on each",
                            "mounts"), "mounts", (sweep(*sweep_size),), ("mounts.json",), "--seed 7"),
        Step("mounts_calibration", what("calibration error: the camera at the design mount, the executive's pose off "
                                        "by up to 5 mm, 0.5° (9 poses), set1 x 3 on each", "mounts"), "mounts",
             (sweep(*sweep_size, "--error", "calibration"),), ("mounts.json",), "--seed 7"),
        Step("mounts_distractors", what("camera moved, with paper, mats, tape, texture and light on the table "
                                        "(`configs/sim_distractors.yaml`)", "mounts"), "mounts",
             (sweep(*sweep_size, "--config", "configs/sim_distractors.yaml"),), ("mounts.json",), "--seed 7"),
        accuracy("accuracy_sgr", "checkpoints/sparse-grconvnet-k10.pt", "Sparse-GRConvNet K = 10 %, the default"),
        accuracy("accuracy_sgi", "checkpoints/sparse-ginnet-k50.pt", "Sparse-GINNet K = 50 %, `--model sparse-ginnet`"),
        Step("bench", what("network latency, batch 1, 224 px, as inference runs them: sparse against dense; "
                           "training images/s on 112-px windows against whole inputs", "bench"), "bench",
             (Command("twin.bench", bench, stdout="bench.json"),), ("bench.json",), "-"),
        Step("faults", what("fault injection, in the twin (and over ROS where it is installed): checks passed",
                            "faults"), "faults",
             (Command("twin.faults", faults, stdout="faults.json", ok=(0, 1)),), ("faults.json",), "-"),
    ]
    # Sparse-GINNet's trials, which the README quotes too: run with --only ginnet.
    ginnet = ("--model", "sparse-ginnet")
    out += [
        Step("ginnet_set1", what("set1 alone, `--model sparse-ginnet`", "set1"), "isolated",
             (trial(*isolated, *ginnet),), ("report.json",), "--seed 0", extra=True),
        Step("ginnet_packed", what("clutter removal, set1 packed, `--model sparse-ginnet`", "clutter"), "clutter",
             (trial("--objects", "set1", "--scene", "packed", *rounds, *ginnet),), ("report.json",), "--seed 0",
             extra=True),
        Step("ginnet_pile", what("clutter removal, set1 in a pile, `--model sparse-ginnet`", "clutter"), "clutter",
             (trial("--objects", "set1", "--scene", "pile", *rounds, *ginnet),), ("report.json",), "--seed 0",
             extra=True),
        Step("ginnet_pile_validation", what("clutter removal, the validation pool in a pile, `--model sparse-ginnet`",
                                            "clutter"), "clutter",
             (trial("--objects", "validation_pool", "--scene", "pile", *rounds, *ginnet),), ("report.json",),
             "--seed 0", extra=True),
    ]
    return out


#: Names ``--only`` takes besides the steps' own.
GROUPS = {
    "default": lambda ss: [s for s in ss if not s.extra],
    "all": lambda ss: list(ss),
    "trials": lambda ss: [s for s in ss if s.kind in ("isolated", "clutter") and not s.extra],
    "sweeps": lambda ss: [s for s in ss if s.kind == "mounts"],
    "accuracy": lambda ss: [s for s in ss if s.kind == "accuracy"],
    "ginnet": lambda ss: [s for s in ss if s.extra],
}


def select(all_steps: list[Step], only: Optional[str]) -> list[Step]:
    """The steps ``--only`` names (step names or ``GROUPS``), in the plan's order.

    Raises:
        ValueError: a name that is neither.
    """
    if not only:
        return GROUPS["default"](all_steps)
    by_name = {s.name: s for s in all_steps}
    chosen: set[str] = set()
    for name in (n.strip() for n in only.split(",") if n.strip()):
        if name in by_name:
            chosen.add(name)
        elif name in GROUPS:
            chosen.update(s.name for s in GROUPS[name](all_steps))
        else:
            raise ValueError(f"unknown step {name!r}: the steps are {', '.join(by_name)}; "
                             f"the groups {', '.join(GROUPS)}")
    return [s for s in all_steps if s.name in chosen]


# ------------------------------------------------------------------------ machine, commit, time
@functools.lru_cache(maxsize=1)
def _machine() -> tuple:
    return tuple(machine_now().items())


def machine() -> dict:
    """The machine a step runs on (found once per process): CPU model, cores, the SIMD level
    torch sees, torch, precision."""
    return dict(_machine())


def machine_now() -> dict:
    import torch

    from twin.machine import cpu_fields
    from twin.nets import sparse_kernel
    from twin.perception.precision import bf16_available

    info = cpu_fields()
    if not info:
        import platform
        info = {"model name": platform.processor() or "unknown"}
    model = info.get("model name", "unknown")
    if "cpu family" in info:               # a virtual CPU's name can be as short as "AMD EPYC"
        model += f" (family {info['cpu family']}, model {info.get('model', '?')})"
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:
        cores = os.cpu_count()
    prec = bf16_available("cpu")
    m = {"cpu_model": model, "cores": cores, "simd": sparse_kernel.cpu_simd(), "torch": torch.__version__,
         "precision": "bf16" if prec.bf16 else "fp32", "precision_reason": prec.reason}
    caps = {k: os.environ[k] for k in avx2_only.SWITCHES if k in os.environ}
    if caps:                               # run under ``experiments.avx2_only`` (or some of its caps)
        m["simd_caps"] = caps
    return m


def machine_line(m: dict) -> str:
    if not m:
        return "-"
    caps = m.get("simd_caps") or {}
    simd = m.get('simd', '?') + (" (every library held to AVX2)" if set(caps) >= set(_ALL_CAPS) else
                                 f" (capped: {', '.join(sorted(caps))})" if caps else "")
    return f"{m.get('cpu_model', '?')}, {m.get('cores', '?')} cores, {simd}, " \
           f"torch {m.get('torch', '?')}, {m.get('precision', '?')}"


#: the caps ``experiments.avx2_only`` always sets (OpenCV's feature list only where it dispatches above AVX2)
_ALL_CAPS = tuple(k for k in avx2_only.SWITCHES if k != "OPENCV_CPU_DISABLE")


def commit(out: Optional[Path] = None) -> str:
    """``git rev-parse --short HEAD``, with ``+dirty`` when the tree has changes (outside ``out``,
    the results being written, which would otherwise make every run dirty)."""
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                              check=True).stdout.strip()
        spec = ["--", "."]
        if out is not None:
            rel = _rel(out)
            if not os.path.isabs(rel):
                spec.append(f":(exclude){rel}")
        status = subprocess.run(["git", "status", "--porcelain", *spec], cwd=ROOT, capture_output=True,
                                text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("+dirty" if status else "")


def duration(seconds: Optional[float]) -> str:
    if seconds is None:
        return "-"
    s = int(round(seconds))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


def now() -> str:
    return dt.datetime.now().astimezone().isoformat(timespec="seconds")


# ------------------------------------------------------------------------------------ running
def run_command(argv: list[str], stdout: Optional[Path], log: Path) -> int:
    """``python -m ARGV`` from the repository root: standard output into ``stdout`` (else the
    log), standard error into the log and onto this process's standard error."""
    with open(log, "ab") as lg:
        lg.write(f"\n$ python -m {' '.join(argv)}\n".encode())
        lg.flush()
        out = open(stdout, "wb") if stdout is not None else lg
        try:
            p = subprocess.Popen([sys.executable, "-m", *argv], cwd=ROOT, stdout=out, stderr=subprocess.PIPE)
            while True:
                chunk = os.read(p.stderr.fileno(), 4096)
                if not chunk:
                    break
                lg.write(chunk)
                lg.flush()
                sys.stderr.buffer.write(chunk)
                sys.stderr.flush()
            return p.wait()
        finally:
            if stdout is not None:
                out.close()


def read_json_output(path: Path) -> object:
    """The JSON document a command printed, where other lines (a library's banner) came before it."""
    text = path.read_text()
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        pass
    dec, start = json.JSONDecoder(), 0
    for line in text.splitlines(keepends=True):
        if line[:1] in ("[", "{"):
            try:
                return dec.raw_decode(text[start:])[0]
            except json.JSONDecodeError:
                pass
        start += len(line)
    raise ValueError(f"{path} holds no JSON document")


def clean_json_output(path: Path, log: Path) -> None:
    """Rewrite ``path`` as the JSON document alone, the rest of what was printed to the log."""
    text = path.read_text()
    try:
        json.loads(text)
        return
    except json.JSONDecodeError:
        doc = read_json_output(path)
    with open(log, "a") as lg:
        lg.write(f"[{path.name}: the command's standard output besides its JSON]\n{text}\n")
    path.write_text(json.dumps(doc, indent=2))


def ensure_data(ds: Dataset, folder: str, log: Path, runner: Callable) -> int:
    """Generate (or finish) the data ``ds`` needs; 0 when it is there."""
    cmds = ds.commands()
    rc = runner(cmds[0].argv(folder), None, log)
    if rc != 0:
        return rc
    if ds.densify is not None:
        src, dense = ROOT / ds.source, ROOT / ds.path
        if not dense.exists():
            try:
                shutil.copytree(src, dense, copy_function=os.link)     # cp -al, as generate_all.sh
            except OSError:
                shutil.rmtree(dense, ignore_errors=True)
                shutil.copytree(src, dense)
        rc = runner(cmds[1].argv(folder), None, log)
    return rc


def load_record(folder: Path) -> Optional[dict]:
    try:
        return json.loads((folder / RECORD).read_text())
    except (OSError, json.JSONDecodeError):
        return None


def state(step: Step, folder: Path) -> str:
    """``done`` (skip), ``resume``, ``changed`` (the settings differ: start again), ``new``."""
    rec = load_record(folder)
    if rec is None:
        return "new" if not folder.exists() or not any(folder.iterdir()) else "changed"
    if rec.get("settings") != step.settings():
        return "changed"
    if rec.get("finished") and all((folder / f).is_file() for f in step.result):
        return "done"
    return "resume"


def write_record(folder: Path, rec: dict) -> None:
    tmp = folder / (RECORD + ".tmp")
    tmp.write_text(json.dumps(rec, indent=2))
    os.replace(tmp, folder / RECORD)


def run_step(step: Step, out: Path, headline_command: str, force: bool = False,
             runner: Callable = run_command, machine_info: Optional[Callable] = None,
             commit_of: Optional[Callable] = None) -> str:
    """Run ``step`` into ``out/<name>`` unless it is done; what happened: ``skipped``,
    ``finished`` or ``failed``."""
    folder = out / step.name
    st = "changed" if force and folder.exists() else state(step, folder)
    if st == "done":
        print(f"headline: {step.name}: done, skipped ({folder / RECORD}; --force to run it again)", flush=True)
        return "skipped"
    if st == "changed":
        print(f"headline: {step.name}: {'--force' if force else 'other settings than recorded'}: "
              f"starting again in {folder}", flush=True)
        shutil.rmtree(folder)
    folder.mkdir(parents=True, exist_ok=True)
    before = load_record(folder) if st == "resume" else None
    rel = _rel(folder)
    # Resumed with the same settings: the trials and sweeps continue their own run (their
    # --resume is harmless where nothing was written yet); the other commands run again.
    resume = st == "resume"
    continues = resume and any(c.resume for c in step.commands)     # its wall time adds to the last leg's
    argvs = [c.argv(rel) + ([c.resume] if resume and c.resume else []) for c in step.commands]
    rec = {"step": step.name, "what": step.what, "kind": step.kind, "settings": step.settings(),
           "commands": [" ".join(["python -m", *a]) + (f" > {rel}/{c.stdout}" if c.stdout else "")
                        for a, c in zip(argvs, step.commands)],
           "data_commands": [c.shown(rel) for d in step.data for c in d.commands()],
           "seeds": step.seeds, "headline_command": headline_command, "started": now(),
           "machine": (machine_info or machine)(), "commit": (commit_of or commit)(out),
           "finished": False, "returncodes": [], "resumed": resume,
           "wall_s_before": (before or {}).get("wall_s", 0.0) if continues else 0.0}
    write_record(folder, rec)
    log = folder / LOG
    print(f"headline: {step.name}: {'resuming' if resume else 'running'} ({log})", flush=True)
    t0 = time.perf_counter()
    ok, completed = True, False
    try:
        t_data = time.perf_counter()
        for ds in step.data:
            rc = ensure_data(ds, rel, log, runner)
            rec["returncodes"].append(rc)
            if rc != 0:
                ok = False
                break
        rec["data_wall_s"] = round(time.perf_counter() - t_data, 1)
        if ok:
            for argv, c in zip(argvs, step.commands):
                stdout = folder / c.stdout if c.stdout else None
                rc = runner(argv, stdout, log)
                rec["returncodes"].append(rc)
                if rc not in c.ok:
                    ok = False
                    break
                if stdout is not None:
                    clean_json_output(stdout, log)
        completed = True
    except ValueError as exc:          # a command printed no JSON
        ok = False
        rec["error"] = str(exc)
        completed = True
    finally:                           # also on an interrupt: the record says where it stopped
        rec["wall_s"] = round(rec["wall_s_before"] + time.perf_counter() - t0, 1)
        rec["ended"] = now()
        rec["interrupted"] = not completed
        rec["finished"] = completed and ok and all((folder / f).is_file() for f in step.result)
        write_record(folder, rec)
    if not rec["finished"]:
        print(f"headline: {step.name}: FAILED (exit codes {rec['returncodes']}; see {log})", file=sys.stderr,
              flush=True)
        return "failed"
    print(f"headline: {step.name}: finished in {duration(rec['wall_s'])}", flush=True)
    return "finished"


# ------------------------------------------------------------------------- reading the results
def pct(x: Optional[float]) -> str:
    if x is None:
        return "-"
    v = round(100 * x, 1)
    return f"{v:.0f} %" if v == int(v) else f"{v:.1f} %"


def _median_timings(attempts: list[dict]) -> dict:
    med = {}
    for k in STAGES:
        vals = [a["timings_ms"][k] for a in attempts if a.get("timings_ms", {}).get(k) is not None]
        if vals:
            med[k] = round(statistics.median(vals), 1)
    return med


def _outcomes(counts: dict) -> str:
    return ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in sorted(counts.items(), key=lambda kv: -kv[1])
                     if v and k != "success")


def figure(step_kind: str, folder: Path) -> dict:
    """The figure a finished step's files hold: ``value`` (the table's text), ``numbers`` (the
    figures as data) and, for trials and sweeps, ``timings_ms`` (median per stage)."""
    if step_kind in ("isolated", "clutter"):
        report = json.loads((folder / "report.json").read_text())
        attempts = report["attempts"]
        n, ok = len(attempts), sum(int(a["success"]) for a in attempts)
        nums = {"attempts": n, "successes": ok, "success_rate": ok / n if n else None,
                "outcomes": {k: v for k, v in report.get("outcomes", {}).items() if v},
                "model": report.get("config", {}).get("model_name"), "tta": report.get("config", {}).get("tta"),
                "bf16": report.get("config", {}).get("bf16")}
        if step_kind == "isolated":
            value = f"{ok}/{n} ({pct(nums['success_rate'])})"
        else:
            rounds = report.get("rounds", [])
            placed = sum(len(r["objects"]) for r in rounds)
            removed = sum(len(r["removed"]) for r in rounds)
            nums.update(grasp_success_rate=report.get("grasp_success_rate"), cleared=report.get("cleared"),
                        rounds=len(rounds), placed=placed, removed=removed)
            value = (f"{pct(nums['grasp_success_rate'])} grasps ({ok}/{n}), "
                     f"{pct(nums['cleared'])} cleared ({removed}/{placed})")
        other = _outcomes(nums["outcomes"])
        return {"value": value + (f"; {other}" if other else ""), "numbers": nums,
                "timings_ms": _median_timings(attempts)}
    if step_kind == "mounts":
        sweep = json.loads((folder / "mounts.json").read_text())
        mounts = {int(k): v for k, v in sweep.get("mounts", {}).items()}
        n = sum(m["attempts"] for m in mounts.values())
        ok = sum(m["successes"] for m in mounts.values())
        rates = [m["success_rate"] for m in mounts.values() if m.get("success_rate") is not None]
        attempts = []
        for i in mounts:
            rp = folder / f"mount_{i}" / "trial" / "report.json"
            if rp.is_file():
                attempts += json.loads(rp.read_text())["attempts"]
        per = ", ".join(str(mounts[i]["successes"]) for i in sorted(mounts))
        value = (f"{ok}/{n} ({pct(ok / n if n else None)}), worst mount {pct(min(rates) if rates else None)}; "
                 f"per mount {per}")
        return {"value": value, "timings_ms": _median_timings(attempts),
                "numbers": {"attempts": n, "successes": ok, "success_rate": ok / n if n else None,
                            "worst_mount": min(rates) if rates else None,
                            "per_mount": {str(i): [mounts[i]["successes"], mounts[i]["attempts"]]
                                          for i in sorted(mounts)},
                            "error": sweep.get("error")}}
    if step_kind == "accuracy":
        parts, nums = [], {}
        for key in ("objectwise", "imagewise"):
            d = read_json_output(folder / f"{key}.json")
            nums[key] = {k: d.get(k) for k in ("accuracy", "correct", "n_images", "tta", "misses")}
            parts.append(f"{key.replace('wise', '-wise')} {pct(d['accuracy'])} ({d['correct']}/{d['n_images']})")
        tta = nums["objectwise"].get("tta")
        return {"value": ", ".join(parts) + (f" ({tta})" if tta else ""), "numbers": nums}
    if step_kind == "bench":
        b = read_json_output(folder / "bench.json")
        inf = b.get("inference_ms") or {}
        p = "bf16" if "bf16" in inf else "fp32"
        ratios = b.get("sparse_dense_ratios") or {}
        parts = []
        for arch, sparse, dense in (("grconvnet", "Sparse-GRConvNet", "GR-ConvNet"),
                                    ("ginnet", "Sparse-GINNet", "GI-NNet")):
            if p in inf and f"sparse-{arch}" in inf[p]:
                parts.append(f"{sparse} {inf[p][f'sparse-{arch}']:.1f} ms against {dense} {inf[p][arch]:.1f} ms "
                             f"(x{ratios.get(f'inference_{p}_{arch}', float('nan')):.2f})")
        value = (f"{p}: " + "; ".join(parts)) if parts else "no inference timed"
        tp = b.get("train_throughput")
        if tp:
            value += f"; training on {tp['crop']['side']}-px windows x{tp['speedup']:.2f} images/s"
        return {"value": value, "numbers": {"inference_ms": inf, "ratios": ratios,
                                            "train_throughput_speedup": (tp or {}).get("speedup"),
                                            "checks": b.get("checks")}}
    if step_kind == "faults":
        checks = read_json_output(folder / "faults.json")
        count = {}
        for c in checks:
            count[c["status"]] = count.get(c["status"], 0) + 1
        judged = sum(v for k, v in count.items() if k != "n/a")
        value = f"{count.get('pass', 0)}/{judged} pass"
        extra = [f"{count[k]} {k}" for k in ("fail", "not measured", "n/a") if count.get(k)]
        failed = [f"[{c['where']}] {c['fault']}" for c in checks if c["status"] in ("fail", "not measured")]
        return {"value": value + (f" ({', '.join(extra)})" if extra else "") +
                (f"; failed: {', '.join(failed)}" if failed else ""),
                "numbers": {"counts": count, "failed": failed}}
    raise ValueError(f"unknown step kind {step_kind!r}")


# ----------------------------------------------------------------------------------- the table
def collect(out: Path, plan: list[Step]) -> list[dict]:
    """One entry per step of ``plan`` (and any other step folder in ``out`` with a record): its
    record and figure, or what is missing."""
    rows = []
    names = [s.name for s in plan]
    kinds = {s.name: s for s in plan}
    others = sorted(p.name for p in out.glob("*/") if p.is_dir() and (p / RECORD).is_file() and p.name not in kinds)
    for name in names + others:
        folder = out / name
        rec = load_record(folder)
        step = kinds.get(name)
        if rec is None:
            if step is not None and not step.extra:
                rows.append({"step": name, "what": step.what, "status": "not run", "value": "not run yet",
                             "seeds": step.seeds, "commands": [c.shown(_rel(folder)) for c in step.commands]})
            continue
        row = {k: rec.get(k) for k in ("step", "what", "seeds", "commands", "data_commands", "machine", "commit",
                                       "started", "ended", "wall_s", "data_wall_s", "headline_command", "returncodes")}
        row["folder"] = _rel(folder)
        if rec.get("finished"):
            try:
                row.update(figure(rec["kind"], folder), status="finished")
            except (OSError, KeyError, ValueError, TypeError) as exc:
                row.update(status="unreadable", value=f"unreadable result ({type(exc).__name__}: {exc})")
        else:
            stopped = rec.get("interrupted") or not rec.get("ended")
            row.update(status="unfinished" if stopped else "failed",
                       value="unfinished (interrupted or running; run again to resume)" if stopped
                       else f"failed (exit codes {rec.get('returncodes')})")
        if step is not None and rec.get("settings") != step.settings():
            row["note"] = "recorded with other settings than this plan's"
        rows.append(row)
    return rows


def _cell(text) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def render(rows: list[dict], title: str, command: str, quick: bool = False) -> str:
    """The generated README: the figures, then the trials' stage timings, then the data commands."""
    how = "python -m experiments.headline" + (" --quick" if quick else "")
    lines = [f"# {title} (generated by `{how}`: do not edit, run it again)", "",
             f"Last written by `{command}`, {now()[:16].replace('T', ' ')}.  One row per figure; each step's files "
             "are in its folder beside this file (`step.json`: its record, `log.txt`: what its commands printed), "
             "all of them in `summary.json`.  What each figure means: `docs/results.md`.", "",
             "| figure | value | seeds | command | machine | commit | date | wall time |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        cmd = "; ".join(f"`{c}`" for c in r.get("commands") or [])
        date = (r.get("ended") or r.get("started") or "-")[:10]
        value = r["value"]
        if r.get("status") == "finished":          # the figure in bold, its detail after it
            head, _, rest = value.partition("; ")
            value = f"**{head}**" + (f"; {rest}" if rest else "")
        lines.append("| " + " | ".join(_cell(x) for x in (
            f"{r['what']} ({r['step']})", value + (f" ({r['note']})" if r.get("note") else ""), r.get("seeds") or "-",
            cmd, machine_line(r.get("machine") or {}), f"`{r['commit']}`" if r.get("commit") else "-", date,
            duration(r.get("wall_s")))) + " |")
    timed = [r for r in rows if r.get("timings_ms")]
    if timed:
        lines += ["", "Median per attempt, ms (`timings_ms` of the attempts in the step's report(s)):", "",
                  "| step | capture | perception | of which self-mask | planning | execution | attempt wall time |",
                  "|---|---|---|---|---|---|---|"]
        for r in timed:
            t = r["timings_ms"]
            lines.append("| " + " | ".join([r["step"]] + [f"{t[k]:,.0f}" if k in t else "-" for k in STAGES]) + " |")
    data = list(dict.fromkeys(c for r in rows for c in r.get("data_commands") or []))
    if data:
        lines += ["", "The held-out data of the accuracy steps (generated under `data/` when missing, reused when "
                      "there; densified in a hard-linked `*_dense` copy):", "", "```"] + data + ["```"]
    return "\n".join(lines) + "\n"


def write_table(out: Path, plan: list[Step], command: str, quick: bool) -> list[dict]:
    rows = collect(out, plan)
    title = "Headline figures, quick" if quick else "Headline figures"
    (out / TABLE).write_text(render(rows, title, command, quick))
    summary = {"generated_by": command, "generated": now(), "quick": quick, "figures": rows}
    (out / SUMMARY).write_text(json.dumps(summary, indent=2))
    return rows


# -------------------------------------------------------------------------------- command line
def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m experiments.headline",
                                 description="Run the figures the README quotes and write them as JSON "
                                             "and a generated table.")
    ap.add_argument("--quick", action="store_true",
                    help=f"tiny versions of the steps, into {_rel(QUICK_OUT)} (checks the chain, measures nothing)")
    ap.add_argument("--only", default=None, metavar="STEP[,STEP]",
                    help=f"run only these steps, or groups ({', '.join(GROUPS)}); default: every step "
                         "but the 'ginnet' ones")
    ap.add_argument("--out", type=Path, default=None, help=f"output folder (default {_rel(DEFAULT_OUT)})")
    ap.add_argument("--force", action="store_true", help="run the selected steps again even where done")
    ap.add_argument("--list", action="store_true", help="list the steps and their commands")
    ap.add_argument("--dry-run", action="store_true", help="say what each selected step would do; run nothing")
    ap.add_argument("--table-only", action="store_true", help="only rebuild README.md and summary.json")
    return ap


def main(argv: Optional[list[str]] = None, runner: Callable = run_command,
         machine_info: Optional[Callable] = None, commit_of: Optional[Callable] = None) -> int:
    args = build_parser().parse_args(argv)
    out = args.out if args.out is not None else (QUICK_OUT if args.quick else DEFAULT_OUT)
    out = Path(os.path.abspath(out))
    command = " ".join(["python -m experiments.headline", *(sys.argv[1:] if argv is None else argv)])
    if out.exists() and not out.is_dir():
        print(f"headline: error: --out {out} is a file, not a folder", file=sys.stderr)
        return 2
    plan = steps(args.quick, _rel(objects_quick_path(out)))
    try:
        chosen = select(plan, args.only)
    except ValueError as exc:
        print(f"headline: error: {exc}", file=sys.stderr)
        return 2
    if args.list or args.dry_run:
        for s in chosen:
            folder = out / s.name
            what = "run again (--force)" if args.force and folder.exists() else state(s, folder)
            st = "" if args.list else f"  [{what}]"
            print(f"{s.name}{' (extra)' if s.extra else ''}: {s.what}{st}")
            for c in [c for d in s.data for c in d.commands()] + list(s.commands):
                print(f"    {c.shown(_rel(folder))}")
        return 0
    out.mkdir(parents=True, exist_ok=True)
    results = {}
    if args.quick and not args.table_only:
        write_objects_quick(out)
    interrupted = False
    if not args.table_only:
        try:
            for s in chosen:
                results[s.name] = run_step(s, out, command, force=args.force, runner=runner,
                                           machine_info=machine_info, commit_of=commit_of)
        except KeyboardInterrupt:       # the step's record says where it stopped: run again to resume
            interrupted = True
            print("\nheadline: interrupted; run the same command again to resume", file=sys.stderr)
    rows = write_table(out, plan, command, args.quick)
    print(f"\nheadline: {out / TABLE}")
    for r in rows:
        print(f"  {r['step']:24s} {r['value']}")
    if interrupted:
        return 130
    failed = [n for n, v in results.items() if v == "failed"]
    if failed:
        print(f"headline: failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
