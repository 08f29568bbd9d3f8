"""The house's shape: imports point down only (common at the bottom; actors and learner on it, never on each
other; deploy on top), lazy imports inside functions included; no module imports itself back through others; no
string names a module or class above its own layer (where an import could hide from this test); every project
import goes through the one import name, ``lanebus``; and every package says what it holds."""

import ast
import re
from pathlib import Path

from tests.helpers import ROOT

RANK = {"common": 0, "actors": 1, "learner": 1, "deploy": 2}  # bench/ and tests/ are outside the layers
DOTTED = re.compile(r"\blanebus\.(common|actors|learner|deploy)\b")


def _sources() -> dict[str, Path]:
    """'lanebus.common.bus.keys' -> its file, for every module of the four layers (packages by their __init__)."""
    out = {}
    for layer in RANK:
        for p in (ROOT / layer).rglob("*.py"):
            parts = p.relative_to(ROOT).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(("lanebus",) + parts)] = p
    return out


def _layer(module: str) -> str:
    return module.split(".")[1]


def _graph() -> dict[str, set[str]]:
    modules = _sources()
    graph = {}
    for name, path in modules.items():
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            targets = []
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                targets = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            deps.update(t for t in targets if t in modules and t != name)
        graph[name] = deps
    return graph


def _upward(m: str, d: str) -> bool:
    rm, rd = RANK[_layer(m)], RANK[_layer(d)]
    return rd > rm or (rm == rd == 1 and _layer(m) != _layer(d))


def test_imports_point_down_only():
    graph = _graph()
    bad = [(m, d) for m, deps in graph.items() for d in deps if _upward(m, d)]
    assert bad == []
    assert len(graph) > 80  # the walk saw the whole house


def test_no_import_cycles():
    graph, state, cycles = _graph(), {}, []

    def visit(node, path):
        state[node] = "open"
        for dep in sorted(graph[node]):
            if state.get(dep) == "open":
                cycles.append(path[path.index(dep):] + [dep])
            elif dep not in state:
                visit(dep, path + [dep])
        state[node] = "done"

    for module in sorted(graph):
        if module not in state:
            visit(module, [module])
    assert cycles == []


def test_no_string_names_a_module_above_its_own_layer():
    """A 'module:Class' path or an importlib name is an import this test's graph cannot see: none point up.
    Docstrings and comments may name what uses a module."""
    bad = []
    for name, path in _sources().items():
        tree = ast.parse(path.read_text())
        docs = {id(n.value) for n in ast.walk(tree) if isinstance(n, ast.Expr) and isinstance(n.value, ast.Constant)}
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docs:
                bad += [(name, node.value[:80]) for m in DOTTED.finditer(node.value)
                        if _upward(name, f"lanebus.{m.group(1)}.x")]
    assert bad == []


def test_every_import_of_the_project_goes_through_lanebus():
    """`import common` would work in a checkout and fail from an installed wheel: none anywhere, tests and
    benchmarks included."""
    bad = []
    for path in [*(p for layer in RANK for p in (ROOT / layer).rglob("*.py")), *(ROOT / "tests").rglob("*.py"),
                 *(ROOT / "bench").rglob("*.py")]:
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([node.module] if isinstance(node, ast.ImportFrom) and node.module and node.level == 0 else
                     [a.name for a in node.names] if isinstance(node, ast.Import) else [])
            bad += [(str(path.relative_to(ROOT)), n) for n in names if n.split(".")[0] in RANK]
    assert bad == []


def test_every_package_says_what_it_holds():
    packages = [p for layer in RANK for p in (ROOT / layer).rglob("__init__.py")]
    assert len(packages) >= 15
    silent = [str(p.relative_to(ROOT)) for p in packages if not ast.get_docstring(ast.parse(p.read_text()))]
    assert silent == []
