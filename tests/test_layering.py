"""The package's architecture, checked from its source: sub-packages import one way only
(ARCHITECTURE.md), no import cycle, imports at module level except optional
dependencies, no private name used across modules, no module over 500 lines and no
function over 80."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "aspace_jax"

#: the floors, bottom first; a module may import its own sub-package and those on lower
#: floors only (two rooms on one floor do not import each other)
FLOORS = {
    "core": 0,
    "io": 1,
    "datasets": 2,
    "plots": 2,
    "prior": 3,
    "tracker": 4,
    "tuning": 5,
    "world": 5,
    "evaluation": 6,
    "experiments": 7,
    "cli": 8,
}
#: dependencies a function may import where it needs them (install extras)
OPTIONAL = {"c3d", "scipy", "imageio_ffmpeg", "cv2", "mediapipe"}


def _modules():
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE.parent)
        name = ".".join(rel.with_suffix("").parts).removesuffix(".__init__")
        yield name, path, ast.parse(path.read_text(encoding="utf-8"))


MODULES = list(_modules())


def _imports(tree):
    """(node, imported dotted names, inside a function) for every import of the module."""
    inner = set()
    for f in ast.walk(tree):
        if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef)):
            inner.update(id(n) for n in ast.walk(f) if isinstance(n, (ast.Import, ast.ImportFrom)))
    for n in ast.walk(tree):
        if isinstance(n, ast.Import):
            yield n, [a.name for a in n.names], id(n) in inner
        elif isinstance(n, ast.ImportFrom) and n.module:
            yield n, [f"{n.module}.{a.name}" for a in n.names] + [n.module], id(n) in inner


def _room(name):
    parts = name.split(".")
    return parts[1] if len(parts) > 2 or (len(parts) == 2 and parts[1] in FLOORS) else None


def test_every_sub_package_has_a_floor():
    rooms = {p.name for p in PACKAGE.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    assert rooms == set(FLOORS)


def test_imports_flow_down_the_floors():
    upward = []
    for name, _path, tree in MODULES:
        room = _room(name)
        if room is None:
            continue
        for node, targets, _inner in _imports(tree):
            for t in targets:
                other = _room(t) if t.startswith("aspace_jax.") else None
                if other is not None and other != room and FLOORS[other] >= FLOORS[room]:
                    upward.append(f"{name}:{node.lineno} imports {t}")
    assert not upward, "\n".join(sorted(set(upward)))


def test_imports_are_at_module_level_except_optional_dependencies():
    inner = [
        f"{name}:{node.lineno} {t}"
        for name, _path, tree in MODULES
        for node, targets, is_inner in _imports(tree)
        if is_inner
        for t in targets[:1]
        if t.split(".")[0] not in OPTIONAL
    ]
    assert not inner, "\n".join(inner)


def test_no_import_cycle_between_modules():
    names = {n for n, _p, _t in MODULES}
    graph = {n: set() for n in names}
    for name, _path, tree in MODULES:
        for _node, targets, is_inner in _imports(tree):
            if not is_inner:
                graph[name].update(t for t in targets if t in names and t != name)
    # a package imports its submodules to export them: that is not a cycle
    graph = {n: {t for t in ts if not n.startswith(t + ".") and not t.startswith(n + ".")} for n, ts in graph.items()}
    state, cycle = {}, []

    def visit(n, stack):
        state[n] = 1
        for t in sorted(graph[n]):
            if state.get(t) == 1:
                cycle.append(stack[stack.index(t) :] + [t])
            elif t not in state:
                visit(t, stack + [t])
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n, [n])
    assert not cycle, cycle


def test_no_private_name_is_imported_across_modules():
    private = [
        f"{name}:{node.lineno} {a.name}"
        for name, _path, tree in MODULES
        for node in ast.walk(tree)
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("aspace_jax")
        for a in node.names
        if a.name.startswith("_") and not a.name.startswith("__")
    ]
    for name, _path, tree in MODULES:
        aliases = {
            a.asname or a.name
            for node in ast.walk(tree)
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("aspace_jax")
            for a in node.names
            if f"{node.module}.{a.name}" in {n for n, _p, _t in MODULES}
        }
        private += [
            f"{name}:{node.lineno} {node.value.id}.{node.attr}"
            for node in ast.walk(tree)
            if isinstance(node, ast.Attribute)
            and isinstance(node.value, ast.Name)
            and node.value.id in aliases
            and node.attr.startswith("_")
            and not node.attr.startswith("__")
        ]
    assert not private, "\n".join(private)


@pytest.mark.parametrize("limit", [500])
def test_modules_are_small(limit):
    big = [f"{n}: {len(p.read_text().splitlines())}" for n, p, _t in MODULES if len(p.read_text().splitlines()) > limit]
    assert not big, big


def test_functions_are_short():
    long = [
        f"{name}.{f.name}: {f.end_lineno - f.lineno + 1} lines"
        for name, _path, tree in MODULES
        for f in ast.walk(tree)
        if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef)) and f.end_lineno - f.lineno + 1 > 80
    ]
    assert not long, "\n".join(long)
