"""The package's shape: no import circles, and the layers import only downwards.

The import graph is read from the sources (every ``import`` and ``from ... import``, those inside
functions included, since a lazy import is how a circle hides; ``if TYPE_CHECKING:`` blocks are
left out, they never run).
"""
import ast
import subprocess
import sys
from pathlib import Path

import pytest

from twin.paths import ROOT

PACKAGES = ("twin", "calibration", "experiments")

#: The core: pure modules every layer may use; they use no simulation scene, driver,
#: network, ROS or command line.  (IK runs on a PyBullet client of its own: ``twin.sim.bullet``.)
CORE = ("twin.config", "twin.validation", "twin.paths", "twin.transforms", "twin.camera", "twin.grasp",
        "twin.grasp_geometry", "twin.safety", "twin.ik", "twin.trajectory", "twin.outcomes", "twin.objects",
        "twin.watchdog", "twin.finger_clearance", "twin.selfmask")
CORE_MAY_USE = set(CORE) | {"twin", "twin.sim", "twin.sim.bullet"}


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}


def _type_checking_lines(tree: ast.AST) -> set[int]:
    lines = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for n in node.body:
                lines.update(range(n.lineno, (n.end_lineno or n.lineno) + 1))
    return lines


def import_graph() -> dict[str, set[str]]:
    """module -> the project modules it imports."""
    modules = _modules()
    graph = {}
    for name, path in modules.items():
        tree = ast.parse(path.read_text(), str(path))
        skip = _type_checking_lines(tree)
        is_pkg = path.name == "__init__.py"
        out = set()
        for node in ast.walk(tree):
            if getattr(node, "lineno", None) in skip:
                continue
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
            else:
                continue
            out |= {t for t in targets if t in modules and t != name}
        graph[name] = out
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


def test_the_cycle_finder_finds_a_circle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set(), "c": {"a", "b"}}) is None


def test_no_import_circles():
    cycle = find_cycle(import_graph())
    assert cycle is None, "import circle: " + " -> ".join(cycle)


def test_the_core_imports_no_higher_layer():
    graph = import_graph()
    bad = {m: sorted(graph[m] - CORE_MAY_USE) for m in CORE if graph[m] - CORE_MAY_USE}
    assert not bad, f"core modules importing higher layers: {bad}"


def test_perception_and_learning_know_no_simulator_and_no_robot():
    graph = import_graph()
    for m, deps in graph.items():
        if m.startswith(("twin.perception", "twin.nets", "twin.datasets")):
            bad = sorted(d for d in deps if d.startswith(("twin.sim", "twin.drivers", "twin.ros", "twin.executive")))
            assert not bad, f"{m} imports {bad}"


#: Command lines that name ROS's errors (to say "install ROS" and exit 2) besides the robot side.
ROS_ERROR_USERS = ("twin.trial", "twin.mirror", "twin.emulate", "twin.faults", "twin.touchoff", "calibration")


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


@pytest.mark.parametrize("module", ["twin.config", "twin.safety", "twin.validation", "twin.drivers",
                                    "twin.sim.world", "twin.perception.detector", "twin.executive"])
def test_each_imports_first_in_a_fresh_interpreter(module):
    r = subprocess.run([sys.executable, "-c", f"import {module}"], capture_output=True, text=True, cwd=ROOT,
                       timeout=120)
    assert r.returncode == 0, r.stderr
