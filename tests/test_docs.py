"""The API reference's cross-references: every dotted name a docstring (or the README or
ARCHITECTURE.md) quotes in backticks, such as `camera.viewpoint` or
`tracker.person.track`, names something that exists.  `make docs` turns the same
references into links; a reference that no longer resolves after a move or a rename is
a broken link there, and fails here."""

from __future__ import annotations

import ast
import importlib
import pkgutil
import re
from pathlib import Path

import aspace_jax

REPO = Path(__file__).resolve().parents[1]
#: roots of names that belong to other libraries (not checked)
EXTERNAL = {
    "jax",
    "lax",
    "jnp",
    "np",
    "numpy",
    "functools",
    "optax",
    "typing",
    "matplotlib",
    "plt",
    "os",
    "sys",
    "time",
}
REF = re.compile(r"(?<![`\w])`([A-Za-z_][\w]*(?:\.[A-Za-z_]\w*)+)`(?!`)")


def _modules():
    mods = {"aspace_jax": aspace_jax}
    for info in pkgutil.walk_packages(aspace_jax.__path__, "aspace_jax."):
        if not info.name.endswith("__main__"):
            mods[info.name] = importlib.import_module(info.name)
    return mods


MODULES = _modules()
#: every class of the package, by name (a docstring may quote `ActionModel.fps`)
CLASSES = {
    name: obj
    for mod in MODULES.values()
    for name, obj in vars(mod).items()
    if isinstance(obj, type) and getattr(obj, "__module__", "").startswith("aspace_jax")
}


def _resolves(ref: str) -> bool:
    head, *rest = ref.split(".")
    if head in EXTERNAL:
        return True
    starts = [m for name, m in MODULES.items() if name == ref or name.endswith("." + head) or name == head]
    if head in CLASSES:
        starts.append(CLASSES[head])
    for start in starts:
        obj, ok = start, True
        for part in rest if start is not CLASSES.get(head) else rest:
            if not hasattr(obj, part):
                sub = MODULES.get(f"{getattr(obj, '__name__', '')}.{part}")
                if sub is None:
                    ok = False
                    break
                obj = sub
            else:
                obj = getattr(obj, part)
        if ok:
            return True
    # a full dotted path of a module, a package's submodule
    return ref in MODULES or ref.replace("aspace_jax.", "", 1) in {n.replace("aspace_jax.", "", 1) for n in MODULES}


def _docstrings():
    for name, mod in MODULES.items():
        path = Path(mod.__file__)
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, (ast.Module, ast.FunctionDef, ast.ClassDef, ast.AsyncFunctionDef)):
                doc = ast.get_docstring(node)
                if doc:
                    yield f"{name}:{getattr(node, 'lineno', 1)}", doc


def test_docstring_references_resolve():
    broken = [
        f"{where} `{m.group(1)}`"
        for where, doc in _docstrings()
        for m in REF.finditer(doc)
        if not _resolves(m.group(1))
    ]
    assert not broken, "\n".join(broken)


def test_documents_name_modules_that_exist():
    broken = []
    for doc in ("README.md", "ARCHITECTURE.md", "benchmarks/README.md"):
        text = (REPO / doc).read_text(encoding="utf-8")
        for m in REF.finditer(text):
            if m.group(1).startswith("aspace_jax.") and not _resolves(m.group(1)):
                broken.append(f"{doc} `{m.group(1)}`")
    assert not broken, "\n".join(broken)


def test_a_broken_reference_is_caught():
    assert _resolves("camera.viewpoint") and _resolves("aspace_jax.tracker.person")
    assert not _resolves("camera.no_such_function") and not _resolves("no_such_module.x")
