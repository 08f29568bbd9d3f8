"""Imports point down only (common at the bottom; actors and learner on it, never on each other; deploy on
top), lazy imports inside functions included, and no module imports itself back through others."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
RANK = {"common": 0, "actors": 1, "learner": 1, "deploy": 2}  # bench/ and tests/ are outside the layers


def _graph() -> dict[str, set[str]]:
    modules = {".".join(p.relative_to(ROOT).with_suffix("").parts): p
               for pkg in RANK for p in (ROOT / pkg).glob("*.py")}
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


def test_imports_point_down_only():
    bad = [(m, d) for m, deps in _graph().items() for d in deps
           if RANK[d.split(".")[0]] > RANK[m.split(".")[0]]
           or (RANK[m.split(".")[0]] == RANK[d.split(".")[0]] == 1 and m.split(".")[0] != d.split(".")[0])]
    assert bad == []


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
    assert len(graph) > 40  # the walk saw the whole house
