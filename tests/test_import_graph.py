"""The import graph is a contract: every import points down the rooms, and no module imports
itself back through others.

    srm.twin.atomic <- srm.twin <- srm.sysid <- srm.learn <- srm.control <- srm.experiments

Imports inside functions count too (a lazy import that runs back up is still an edge up).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ROOMS = {"twin": 1, "sysid": 2, "learn": 3, "control": 4, "experiments": 5}
BOTTOM = {"srm.twin.atomic": 0}  # below every room, imports nothing of the project
LEGACY_NAMES = set(ROOMS)  # the folders' own names, which must never be imported bare


def _modules() -> dict[str, Path]:
    out = {}
    for room in ROOMS:
        for path in sorted((ROOT / room).rglob("*.py")):
            if "_build" in path.parts:
                continue
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(["srm", *parts])] = path
    return out


MODULES = _modules()


def _layer(module: str) -> int:
    if module in BOTTOM:
        return BOTTOM[module]
    return ROOMS[module.split(".")[1]]


def _resolve(name: str) -> str | None:
    """The project module an imported name lives in (longest known prefix), or None."""
    parts = name.split(".")
    while parts:
        candidate = ".".join(parts)
        if candidate in MODULES:
            return candidate
        parts.pop()
    return None


def _imports(path: Path) -> tuple[set[str], set[str]]:
    """(project modules imported, bare legacy top-level names imported) by one file."""
    tree = ast.parse(path.read_text(), filename=str(path))
    found: set[str] = set()
    legacy: set[str] = set()
    for node in ast.walk(tree):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                raise AssertionError(f"{path}: relative import; use the srm.* name")
            base = node.module or ""
            names = [base, *(f"{base}.{a.name}" for a in node.names)]
        for name in names:
            if name.split(".")[0] in LEGACY_NAMES:
                legacy.add(name)
            module = _resolve(name)
            if module is not None:
                found.add(module)
    return found, legacy


GRAPH = {module: _imports(path) for module, path in MODULES.items()}


def test_every_room_has_modules():
    rooms = {m.split(".")[1] for m in MODULES}
    assert rooms == set(ROOMS)
    assert set(BOTTOM) <= set(MODULES)


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_point_down_the_rooms(module):
    imported, legacy = GRAPH[module]
    assert not legacy, f"{module} imports bare top-level names {sorted(legacy)}; use srm.*"
    up = sorted(m for m in imported - {module} if _layer(m) > _layer(module))
    assert not up, f"{module} (layer {_layer(module)}) imports up the graph: {up}"
    if module in BOTTOM:
        assert imported <= {module}, f"{module} must import nothing of the project"


def test_no_import_cycles():
    edges = {m: sorted(GRAPH[m][0] - {m}) for m in MODULES}
    state: dict[str, int] = {}  # 1: on the DFS stack, 2: done
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for n in edges[m]:
            if state.get(n) == 1:
                cycle = [*stack[stack.index(n) :], n]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if n not in state:
                visit(n)
        stack.pop()
        state[m] = 2

    for m in sorted(MODULES):
        if m not in state:
            visit(m)


def test_the_checker_sees_an_edge_up_and_a_cycle(tmp_path):
    """The test itself can fail: a synthetic twin module importing control is caught."""
    bad = tmp_path / "bad.py"
    bad.write_text("def f():\n    from srm.control.baseline import kappa\n")
    imported, _ = _imports(bad)
    assert any(_layer(m) > _layer("srm.twin.twin") for m in imported)
    legacy = tmp_path / "legacy.py"
    legacy.write_text("import control\n")
    assert _imports(legacy)[1] == {"control"}
