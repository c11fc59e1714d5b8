"""The package's shape: every module in one layer, the layers ranked, every import going down or
sideways, no import circles, and PyBullet only where the layers say.

The layers, lowest first (README.md, "How the pipeline reads"; twin/__init__.py lists them too):

0 core
    pure modules every layer may use: no scene, driver, network, ROS, command line or PyBullet.
1 kinematics
    PyBullet on clients of their own, holding the robot alone: IK (``twin.ik``), the robot's own
    pixels (``twin.selfmask``) and the client helper both they and the simulation connect
    through (``twin.bullet``).  No scene, so they serve the real robot too; they sit below
    perception and the drivers, which the executive and the real driver feed from them.
2 perception & learning
    one rank: the detector runs the networks, and the datasets preprocess and decode as the
    detector does, so each imports the other's modules.
3 robot
    the driver interface, its composition, the real drivers, ROS.
4 simulation
    ``twin.sim`` and ``twin.datagen``.  The data generator builds its scenes in PyBullet on the
    twin's world and camera, with a floating gripper and object loading of its own: it is a use
    of the simulator, not of the learning layer, whose data format (``twin.datasets``) it writes
    from above.  Only commands use it (``twin.evaluate`` re-executes recorded grasps with
    ``twin.datagen.check``).
5 executive
    one grasp attempt, on any driver.
6 commands
    the command lines of ``twin``, ``calibration`` and ``experiments``.

The import graph is read from the sources: every ``import`` and ``from ... import``, those inside
functions included (a lazy import is how an upward edge or a circle hides), and every string
that names a project module, ``"module"`` or ``"module:attr"`` (registries such as the drivers',
``importlib.import_module`` arguments, ``python -m`` commands spawned).  ``if TYPE_CHECKING:``
blocks are left out: they never run.

One upward edge is allowed, by name only: the driver composition (``COMPOSITION``) reaches the
twin's driver and preview (simulation) through the ``"module:Class"`` strings of its registries,
imported when a setup selects them; no import statement of it may reach the simulation.
"""
import ast
import functools
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from twin.paths import ROOT

PACKAGES = ("twin", "calibration", "experiments")

#: (layer, its modules), lowest rank first: a module's rank is its layer's index.  A name
#: ending in ``.*`` is that package and everything in it; any other name is one module.
LAYERS = (
    ("core", ("twin", "twin.config", "twin.validation", "twin.paths", "twin.machine", "twin.transforms", "twin.camera",
              "twin.grasp", "twin.grasp_geometry", "twin.finger_clearance", "twin.safety", "twin.watchdog",
              "twin.trajectory", "twin.outcomes", "twin.objects", "twin.fidelity", "twin.shapes", "twin.cluster")),
    ("kinematics", ("twin.bullet", "twin.ik", "twin.hulls", "twin.selfmask")),
    ("perception & learning", ("twin.perception.*", "twin.nets.*", "twin.datasets.*")),
    ("robot", ("twin.drivers.*", "twin.ros.*")),
    ("simulation", ("twin.sim.*", "twin.datagen.*")),
    ("executive", ("twin.executive.*",)),
    ("commands", ("twin.trial", "twin.mounts", "twin.train", "twin.evaluate", "twin.bench", "twin.scene",
                  "twin.mirror", "twin.emulate", "twin.faults", "twin.touchoff", "twin.wrenchcheck", "calibration.*",
                  "experiments.*")),
)
RANK = {layer: rank for rank, (layer, _) in enumerate(LAYERS)}

#: The layers that may import PyBullet.
PYBULLET_LAYERS = ("kinematics", "simulation")
#: PyBullet's top-level modules.  (``pybullet_data``, the folder of meshes and URDFs shipped with
#: it, is not among them: importing it loads no engine, and ``twin.paths`` only asks it where it is.)
PYBULLET = ("pybullet", "pybullet_utils", "pybullet_envs")

#: The driver composition: the one module that may reach a higher layer (the simulation), and
#: only through string imports (``DRIVERS``, ``PREVIEW``).
COMPOSITION = "twin.drivers.compose"
COMPOSITION_MAY_NAME = ("simulation",)


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}


def _covers(pattern: str, module: str) -> bool:
    if pattern.endswith(".*"):
        return module == pattern[:-2] or module.startswith(pattern[:-1])
    return module == pattern


def layers_of(module: str) -> list[str]:
    """The layers whose lists name ``module`` (one, for a module in its place)."""
    return [layer for layer, patterns in LAYERS if any(_covers(p, module) for p in patterns)]


def layer_of(module: str) -> str:
    (layer,) = layers_of(module)
    return layer


def _type_checking_lines(tree: ast.AST) -> set[int]:
    lines = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for n in node.body:
                lines.update(range(n.lineno, (n.end_lineno or n.lineno) + 1))
    return lines


def _function_lines(tree: ast.AST) -> set[int]:
    lines = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            lines.update(range(node.lineno, (node.end_lineno or node.lineno) + 1))
    return lines


#: A string naming a module, dotted, optionally with ``:attr`` (one word alone, such as the
#: dataset kind "twin", is a word).
_MODULE_STRING = re.compile(r"^([A-Za-z_]\w*(?:\.[A-Za-z_]\w*)+)(?::[A-Za-z_]\w*)?$")


@dataclass(frozen=True)
class Edge:
    """One import of ``target`` by ``source``: kind "import" (module level), "lazy" (inside a
    function) or "string" (a string naming it), at ``line``."""

    source: str
    target: str
    kind: str
    line: int

    def __str__(self) -> str:
        return (f"{self.source} ({layer_label(self.source)}) -> {self.target} ({layer_label(self.target)}): "
                f"{self.kind}, line {self.line}")


def layer_label(module: str) -> str:
    found = layers_of(module)
    return f"{found[0]}, rank {RANK[found[0]]}" if len(found) == 1 else "no layer" if not found else "/".join(found)


def _imports(name: str, path: Path, tree: ast.AST, known) -> list[tuple[str, str, int]]:
    """(target, kind, line) for every import of ``name``'s source whose target ``known`` accepts."""
    skip, lazy = _type_checking_lines(tree), _function_lines(tree)
    is_pkg = path.name == "__init__.py"
    out = []
    for node in ast.walk(tree):
        line = getattr(node, "lineno", None)
        if line in skip:
            continue
        kind = "lazy" if line in lazy else "import"
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_pkg else name.split(".")[:-1]
                base = base[:len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            targets = [mod] + [f"{mod}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            m = _MODULE_STRING.match(node.value)
            targets, kind = ([m.group(1)] if m else []), "string"
        else:
            continue
        out += [(t, kind, line) for t in targets if known(t)]
    return out


@functools.lru_cache(maxsize=None)
def _tree(path: Path) -> ast.AST:
    """``path`` parsed, once per test process (the tests below all read every source)."""
    return ast.parse(path.read_text(), str(path))


@functools.lru_cache(maxsize=None)
def _import_edges() -> tuple[Edge, ...]:
    modules = _modules()
    edges = set()
    for name, path in modules.items():
        tree = _tree(path)
        for target, kind, line in _imports(name, path, tree, lambda t: t in modules):
            if target != name:
                edges.add(Edge(name, target, kind, line))
    return tuple(sorted(edges, key=lambda e: (e.source, e.target, e.line, e.kind)))


def import_edges() -> list[Edge]:
    """Every import edge between the project's modules (self-imports left out)."""
    return list(_import_edges())


def import_graph() -> dict[str, set[str]]:
    """module -> the project modules it imports (any kind of edge)."""
    graph = {name: set() for name in _modules()}
    for e in import_edges():
        graph[e.source].add(e.target)
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import circle as a path [a, b, ..., a], or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n):
        state[n] = 1
        stack.append(n)
        for m in sorted(graph.get(n, ())):
            if state.get(m) == 1:
                return stack[stack.index(m):] + [m]
            if m not in state:
                found = visit(m)
                if found:
                    return found
        stack.pop()
        state[n] = 2
        return None

    for n in sorted(graph):
        if n not in state:
            found = visit(n)
            if found:
                return found
    return None


def upward_edges(edges) -> list[Edge]:
    """The edges that go to a higher layer, less the composition's string imports."""
    bad = []
    for e in edges:
        if len(layers_of(e.source)) != 1 or len(layers_of(e.target)) != 1:
            continue                            # test_every_module_is_in_exactly_one_layer says so
        if RANK[layer_of(e.target)] <= RANK[layer_of(e.source)]:
            continue
        if e.source == COMPOSITION and e.kind == "string" and layer_of(e.target) in COMPOSITION_MAY_NAME:
            continue
        bad.append(e)
    return bad


def test_the_cycle_finder_finds_a_circle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set(), "c": {"a", "b"}}) is None


def test_the_edge_reader_sees_lazy_and_string_imports(tmp_path):
    src = ('"""doc"""\nimport a.b\nfrom typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import a.hidden\n'
           'REG = {"x": "a.reg:Cls", "word": "a", "text": "a.reg: not a name"}\n'
           'def f():\n    from a import lazy\n    return "a.b"\n')
    (tmp_path / "m.py").write_text(src)
    known = {"a", "a.b", "a.hidden", "a.reg", "a.lazy"}.__contains__
    found = sorted(_imports("m", tmp_path / "m.py", ast.parse(src), known))
    assert found == [("a", "lazy", 8), ("a.b", "import", 2), ("a.b", "string", 9), ("a.lazy", "lazy", 8),
                     ("a.reg", "string", 6)]


def test_every_module_is_in_exactly_one_layer():
    unplaced = {m: layers_of(m) for m in _modules() if len(layers_of(m)) != 1}
    assert not unplaced, ("modules in no layer or in several (add each to one of LAYERS): "
                          + ", ".join(f"{m}: {found or 'none'}" for m, found in sorted(unplaced.items())))


def test_every_layer_entry_names_a_module():
    modules = _modules()
    stale = [p for _, patterns in LAYERS for p in patterns if not any(_covers(p, m) for m in modules)]
    assert not stale, f"LAYERS names modules that do not exist: {stale}"


def test_every_import_goes_down_or_sideways():
    """Each edge's target ranks at or below its source, the composition's string imports of the
    simulation aside; every offending edge is listed."""
    bad = upward_edges(import_edges())
    assert not bad, f"{len(bad)} imports of a higher layer:\n  " + "\n  ".join(map(str, bad))


def test_the_composition_reaches_the_simulation_only_by_name():
    named = [e for e in import_edges() if e.source == COMPOSITION and layer_of(e.target) in COMPOSITION_MAY_NAME]
    assert named, f"{COMPOSITION} names no twin driver or preview: is it still the composition point?"
    assert all(e.kind == "string" for e in named), [str(e) for e in named if e.kind != "string"]


def test_the_rank_check_catches_an_upward_edge():
    up = [Edge("twin.sim.stage", "twin.executive", "import", 1), Edge(COMPOSITION, "twin.sim.world", "lazy", 1),
          Edge("twin.drivers.base", "twin.sim.driver", "string", 1)]
    fine = [Edge(COMPOSITION, "twin.sim.driver", "string", 1), Edge("twin.trial", "twin.sim.stage", "import", 1),
            Edge("twin.datasets", "twin.perception.preprocess", "import", 1)]
    assert upward_edges(up + fine) == up


def pybullet_imports() -> list[tuple[str, str, int]]:
    """(module, what it imports of PyBullet, line) for every import of PyBullet, those inside
    functions and ``import_module("pybullet...")`` included."""
    def is_pybullet(t: str) -> bool:
        return t.split(".")[0] in PYBULLET

    out = []
    for name, path in _modules().items():
        tree = _tree(path)
        skip = _type_checking_lines(tree)
        for node in ast.walk(tree):
            if getattr(node, "lineno", None) in skip:
                continue
            if isinstance(node, ast.Import):
                out += [(name, a.name, node.lineno) for a in node.names if is_pybullet(a.name)]
            elif isinstance(node, ast.ImportFrom) and not node.level and is_pybullet(node.module or ""):
                out.append((name, node.module, node.lineno))
            elif (isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant)
                  and isinstance(node.args[0].value, str) and is_pybullet(node.args[0].value)
                  and ast.unparse(node.func).split(".")[-1] in ("import_module", "__import__")):
                out.append((name, node.args[0].value, node.lineno))
    return out


def test_pybullet_is_imported_only_by_the_kinematics_and_the_simulation():
    found = pybullet_imports()
    assert any(m == "twin.ik" for m, _, _ in found), "the PyBullet import reader found no import in twin.ik"
    bad = [f"{m} ({layer_label(m)}) imports {what}, line {line}" for m, what, line in found
           if not (len(layers_of(m)) == 1 and layer_of(m) in PYBULLET_LAYERS)]
    assert not bad, f"PyBullet imported outside {PYBULLET_LAYERS}:\n  " + "\n  ".join(bad)


def test_no_import_circles():
    cycle = find_cycle(import_graph())
    assert cycle is None, "import circle: " + " -> ".join(cycle)


#: Command lines that name ROS's errors (to say "install ROS" and exit 2) besides the robot side,
#: or speak to the emulator's own topics (``--operator emulator`` of the trial and the wrench check).
ROS_ERROR_USERS = ("twin.trial", "twin.mirror", "twin.emulate", "twin.faults", "twin.touchoff", "twin.wrenchcheck",
                   "calibration")


def test_ros_is_reached_only_by_the_robot_side():
    graph = import_graph()
    users = sorted(m for m, deps in graph.items() if any(d.startswith("twin.ros") for d in deps)
                   and not m.startswith("twin.ros"))
    assert all(m.startswith(("twin.drivers", "twin.sim") + ROS_ERROR_USERS) for m in users), users


def test_every_module_is_in_the_package_index():
    """``twin/__init__.py`` lists every module and subpackage of ``twin`` by name."""
    index = (ROOT / "twin" / "__init__.py").read_text()
    names = sorted({m.split(".")[1] for m in _modules() if m.startswith("twin.") and m.count(".") == 1})
    missing = [n for n in names if f"{n}" not in index.split('"""')[1]]
    assert not missing, f"twin/__init__.py does not list {missing}"


def _readme_rows() -> list[tuple[str, list[str]]]:
    """(layer, the module paths of its "module" cell) for each row of README's layer table."""
    text = (ROOT / "README.md").read_text()
    section = text.split("## How the pipeline reads", 1)[1].split("\n## ", 1)[0]
    rows = []
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 3 and cells[0] not in ("layer", "---"):
            rows.append((cells[0], re.findall(r"`([^`]+)`", cells[2])))
    return rows


def _readme_modules(path: str) -> list[str]:
    """The modules a README path names: a ``.py`` file (globs allowed), or a package folder."""
    if "*" in path:
        return [_module_name(p) for p in sorted(ROOT.glob(path)) if p.suffix == ".py"]
    if path.endswith(".py"):
        return [_module_name(ROOT / path)]
    if path.endswith("/") and (ROOT / path / "__init__.py").exists():
        return [path.rstrip("/").replace("/", ".")]
    return []                                   # data: robots/, configs/, objects/, ...


def test_the_readme_table_lists_the_layers_in_rank_order():
    rows = _readme_rows()
    layers = [layer for layer, _ in rows]
    assert set(layers) == set(RANK), f"README's table has layers {sorted(set(layers))}, the test {list(RANK)}"
    assert [RANK[x] for x in layers] == sorted(RANK[x] for x in layers), f"README's table is not in rank order: {layers}"
    wrong = [f"{m}: README says {layer}, the test {layers_of(m)}" for layer, paths in rows for p in paths
             for m in _readme_modules(p) if layers_of(m) != [layer]]
    assert not wrong, "README's table and LAYERS disagree:\n  " + "\n  ".join(wrong)


def test_the_drivers_import_no_simulator_and_no_pybullet():
    code = ("import sys, twin.drivers; "
            "print(sorted(m for m in sys.modules if m.startswith('twin.sim') or m.split('.')[0] in %r))" % (PYBULLET,))
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]", f"importing twin.drivers imported {r.stdout.strip()}"


def test_pybullet_errors_come_out_of_the_drivers_as_driver_errors(setup_config):
    """Above the kinematics and the simulation nobody imports PyBullet, so nobody can catch its
    errors: the twin's driver, the preview and the judges raise ``DriverError``, the kinematics
    ``KinematicsError`` (both ``RuntimeError``), from a client gone away."""
    from twin.drivers import DriverError, create_driver
    from twin.ik import KinematicsError
    from twin.objects import ObjectSpec
    from twin.paths import OBJECTS_DIR
    from twin.sim.preview import PreviewDriver, TwinPreview
    from twin.sim.stage import TwinJudge
    from twin.sim.world import World

    with World(setup_config.robot) as w:
        d = create_driver(setup_config, world=w)
        d.connect()
        kin, q = d.kinematics["right"], d.joint_positions("right")
        preview = PreviewDriver(d, TwinPreview(w), mirror=True)
        w.place_objects([ObjectSpec(name="block", urdf=OBJECTS_DIR / "urdf" / "toy_cube.urdf")],
                        np.random.default_rng(0))
        w.client.disconnect()
        for verb in (lambda: d.joint_positions("right"), d.capture, lambda: d.gripper_open("right"), d.stop,
                     lambda: d.held_object("right"), preview.sync_twin,
                     lambda: TwinJudge(w, "block").verify(d, "right")):
            with pytest.raises(DriverError, match="pybullet: ") as caught:
                verb()
            assert type(caught.value.__cause__).__module__ == "pybullet"
        kin.client.disconnect()
        with pytest.raises(KinematicsError, match="pybullet: "):
            kin.fk(q)
        kin.client = None


@pytest.mark.parametrize("module", ["twin.config", "twin.safety", "twin.validation", "twin.drivers",
                                    "twin.sim.world", "twin.sim.stage", "twin.perception.detector",
                                    "twin.executive"])
def test_each_imports_first_in_a_fresh_interpreter(module):
    r = subprocess.run([sys.executable, "-c", f"import {module}"], capture_output=True, text=True, cwd=ROOT,
                       timeout=120)
    assert r.returncode == 0, r.stderr
