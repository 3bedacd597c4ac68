"""The package's import graph, read with ``ast``: pure folders stay pure, layers point down, no circles.

Every module of the installed package is parsed (the folders of ``[tool.setuptools.package-dir]`` in
``pyproject.toml``; ``bench/`` and ``tests/`` are outside it). An *import* is every ``import`` and
``from ... import`` statement at any depth (module level, inside functions, under ``if TYPE_CHECKING:``)
and every ``importlib.import_module("...")``, ``__import__("...")`` and ``importlib.resources.files("...")``
with a literal name: each makes the importing module depend on the other one, whether it runs at import
time, on first call, or only for the type checker. ``from pkg import name`` points at the module
``pkg.name`` when there is one, else at ``pkg``; importing ``a.b.c`` runs the ``__init__`` of ``a`` and
``a.b`` too, but those implicit parent edges are not drawn (every re-exporting ``__init__`` would close
a circle with its own submodules).

Circles: type-only imports (under ``TYPE_CHECKING``) count. Python tolerates them, but a circle through
a type annotation is still two modules that know each other, which is what the issue forbids; the
usual way out is to move the shared type down to a module both can import.

This replaces the fresh-interpreter probe of ``sys.modules``, which could not see ``time`` (always
loaded by the interpreter) nor an import inside a function that the probe never called.
"""

from __future__ import annotations

import ast
import tomllib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
TOP = "trustpatrol"

#: Folders whose modules must be pure: no I/O library, no clock, no thread, no process.
PURE = ("common.model", "common.wire", "agents.core", "authority.core")
#: Standard and third-party modules a pure module must not import (by their first dotted part). The issue's
#: list, plus the other ways to a clock, a thread, a socket or a process.
IMPURE_LIBRARIES = frozenset({"zenoh", "asyncio", "time", "threading", "socket", "subprocess",
                              "multiprocessing", "concurrent", "selectors", "signal", "datetime", "sched"})
#: Folders of the package a pure module must not import, whatever the layer table says.
IMPURE_FOLDERS = ("common.runtime", "deploy", "experiments", "cli", "api")

#: Size limits (the issue's "small cores"): lines per module, for every module of the package and of ``bench/``
#: (so that no module drifts past what a newcomer reads in one sitting); lines per class, in the pure folders.
MAX_MODULE_LINES = 400
MAX_CLASS_LINES = 250

#: Layer -> the layers it may import (its own included). A module belongs to the longest layer name that
#: prefixes its name below ``trustpatrol.``; "" is the top (``trustpatrol/``: the CLI, the API).
LAYERS: dict[str, tuple[str, ...]] = {
    "common.model": ("common.model",),
    "common.wire": ("common.model", "common.wire"),
    "common.runtime": ("common",),
    "common": ("common",),
    "agents.core": ("common.model", "common.wire", "agents.core"),
    "authority.core": ("common.model", "common.wire", "authority.core"),
    "agents": ("common", "agents"),
    "authority": ("common", "authority"),
    "deploy": ("common", "agents", "authority", "deploy"),
    "experiments": ("common", "agents", "authority", "deploy", "experiments"),
    "": ("",),
}


@dataclass(frozen=True)
class Import:
    """One import statement (or literal dynamic import) of a module."""

    module: str  # the importing module
    target: str  # the imported module, absolute (resolved against the package tree when it is ours)
    line: int
    type_only: bool  # under ``if TYPE_CHECKING:``

    def __str__(self) -> str:
        return f"{self.module}:{self.line} imports {self.target}{' (TYPE_CHECKING)' if self.type_only else ''}"


def package_modules(repo: Path = REPO) -> dict[str, Path]:
    """Module name -> file of every module of the package, from pyproject's package-dir mapping."""
    config = tomllib.loads((repo / "pyproject.toml").read_text())
    mapping: dict[str, str] = config["tool"]["setuptools"]["package-dir"]
    modules: dict[str, Path] = {}
    for package, folder in mapping.items():
        root = repo / folder
        for path in sorted(root.rglob("*.py")):
            parts = [p for p in path.relative_to(root).with_suffix("").parts if p != "__init__"]
            modules[".".join([package, *parts])] = path
    return modules


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _dynamic_name(call: ast.Call) -> str | None:
    """The literal module name of ``importlib.import_module("x")``, ``__import__("x")``, ``files("x")``."""
    func = call.func
    name = func.id if isinstance(func, ast.Name) else func.attr if isinstance(func, ast.Attribute) else ""
    if name not in ("import_module", "__import__", "files") or not call.args:
        return None
    arg = call.args[0]
    if isinstance(arg, ast.Constant) and isinstance(arg.value, str) and all(
            part.isidentifier() for part in arg.value.split(".")):
        return arg.value
    return None


def _walk(node: ast.AST, type_only: bool = False) -> Iterator[tuple[ast.AST, bool]]:
    """Every node below ``node``, with whether it sits under ``if TYPE_CHECKING:``."""
    for child in ast.iter_child_nodes(node):
        if isinstance(child, ast.If) and _is_type_checking(child.test):
            for stmt in child.body:
                yield stmt, True
                yield from _walk(stmt, True)
            for stmt in child.orelse:
                yield stmt, type_only
                yield from _walk(stmt, type_only)
            continue
        yield child, type_only
        yield from _walk(child, type_only)


def imports_of(name: str, source: str, known: Iterable[str] = (), is_package: bool = False) -> list[Import]:
    """The imports of module ``name`` (its ``source``); ``known``: the package's module names."""
    known = set(known)
    package = name if is_package else name.rpartition(".")[0]
    found: list[Import] = []
    for node, type_only in _walk(ast.parse(source)):
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]
        elif isinstance(node, ast.Call) and (dynamic := _dynamic_name(node)):
            targets = [dynamic]
        found += [Import(name, t, node.lineno, type_only) for t in dict.fromkeys(targets)]
    return found


def layer_of(module: str) -> str:
    """The layer of a package module (see :data:`LAYERS`)."""
    rel = module.removeprefix(TOP).removeprefix(".")
    return max((layer for layer in LAYERS if layer == "" or rel == layer or rel.startswith(layer + ".")),
               key=len)


def _inside(module: str, folder: str) -> bool:
    rel = module.removeprefix(TOP).removeprefix(".")
    return folder == "" or rel == folder or rel.startswith(folder + ".")


def purity_problems(imports: Iterable[Import]) -> list[str]:
    """The imports of pure modules that reach an I/O library or a non-pure folder of the package."""
    problems = []
    for imp in imports:
        if not any(_inside(imp.module, folder) for folder in PURE):
            continue
        if imp.target.split(".")[0] in IMPURE_LIBRARIES:
            problems.append(f"{imp}: an I/O library in a pure module")
        elif imp.target.startswith(f"{TOP}.") and any(_inside(imp.target, f) for f in IMPURE_FOLDERS):
            problems.append(f"{imp}: a pure module depends on the I/O or run layer")
    return problems


def layer_problems(imports: Iterable[Import]) -> list[str]:
    """The imports of package modules that point to a layer their own layer may not import."""
    problems = []
    for imp in imports:
        if imp.target != TOP and not imp.target.startswith(f"{TOP}."):
            continue
        layer, target = layer_of(imp.module), layer_of(imp.target)
        if not any(_inside(imp.target, allowed) for allowed in LAYERS[layer]):
            problems.append(f"{imp}: layer {layer or TOP!r} may not import layer {target or TOP!r}")
    return problems


def circles(imports: Iterable[Import]) -> list[list[str]]:
    """The import circles: strongly connected components of more than one module (Tarjan), sorted."""
    graph: dict[str, set[str]] = {}
    for imp in imports:
        if imp.target != imp.module:
            graph.setdefault(imp.module, set()).add(imp.target)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:  # recursion depth is bounded by the number of modules (about 100)
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(found)


def _edges_within(component: list[str], imports: Iterable[Import]) -> list[str]:
    members = set(component)
    return [str(i) for i in imports if i.module in members and i.target in members]


# ------------------------------------------------------------------------------------------------ tests

class Imports(list[Import]):
    """The package's imports (a short repr: a failing test prints its problems, not 700 imports)."""

    def __repr__(self) -> str:
        return f"<{len(self)} imports>"


@pytest.fixture(scope="module")
def imports() -> Imports:
    modules = package_modules()
    found = Imports()
    for name, path in modules.items():
        found += imports_of(name, path.read_text(), modules, is_package=path.name == "__init__.py")
    return found


def test_every_folder_of_the_package_is_read() -> None:
    modules = package_modules()
    for folder in ("agents", "agents.core", "authority", "authority.core", "common", "common.model",
                   "common.wire", "common.runtime", "deploy", "experiments"):
        assert f"{TOP}.{folder}" in modules, folder
    assert f"{TOP}.cli" in modules and f"{TOP}.common.model.graph" in modules
    assert len(modules) > 50


def test_pure_folders_import_no_io(imports: list[Import]) -> None:
    problems = purity_problems(imports)
    assert problems == [], "\n".join(problems)


def test_no_import_points_up_a_layer(imports: list[Import]) -> None:
    problems = layer_problems(imports)
    assert problems == [], "\n".join(problems)


def test_no_import_circle(imports: list[Import]) -> None:
    found = circles(imports)
    assert found == [], "\n\n".join("\n".join(_edges_within(c, imports)) for c in found)


def bench_modules(repo: Path = REPO) -> dict[str, Path]:
    """Module name -> file of every module of ``bench/`` (outside the package, run as ``python -m bench.X``)."""
    root = repo / "bench"
    return {".".join(["bench", *p.relative_to(root).with_suffix("").parts]): p for p in sorted(root.rglob("*.py"))}


def module_size_problems(name: str, source: str) -> list[str]:
    """A module over :data:`MAX_MODULE_LINES` lines."""
    lines = len(source.splitlines())
    return [f"{name}: {lines} lines (at most {MAX_MODULE_LINES})"] if lines > MAX_MODULE_LINES else []


def size_problems(name: str, source: str) -> list[str]:
    """A pure module over :data:`MAX_MODULE_LINES` lines, or a class of it over :data:`MAX_CLASS_LINES`."""
    problems = module_size_problems(name, source)
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ClassDef) and node.end_lineno is not None:
            length = node.end_lineno - node.lineno + 1
            if length > MAX_CLASS_LINES:
                problems.append(f"{name}:{node.lineno} class {node.name}: {length} lines (at most {MAX_CLASS_LINES})")
    return problems


def test_pure_modules_and_classes_are_small() -> None:
    problems = [p for name, path in package_modules().items() if any(_inside(name, f) for f in PURE)
                for p in size_problems(name, path.read_text())]
    assert problems == [], "\n".join(problems)


def test_no_module_of_the_package_or_of_bench_is_over_the_line_limit() -> None:
    modules = {**package_modules(), **bench_modules()}
    assert "bench.benchmark" in modules and f"{TOP}.cli" in modules and f"{TOP}.deploy.launcher" in modules
    problems = [p for name, path in modules.items() for p in module_size_problems(name, path.read_text())]
    assert problems == [], "split these along a seam (issue 9):\n" + "\n".join(problems)


# ------------------------------------------------------------- the checker notices what it must notice

KNOWN = {"trustpatrol.common.model.graph", "trustpatrol.common.model.a", "trustpatrol.common.model.b",
         "trustpatrol.common.wire.keys", "trustpatrol.deploy.launcher"}


def _imports(name: str, source: str, is_package: bool = False) -> list[Import]:
    return imports_of(name, source, KNOWN | {name}, is_package)


@pytest.mark.parametrize("source", [
    "import time\n",
    "from time import monotonic\n",
    "def f():\n    import asyncio\n",
    "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import zenoh\n",
    "import threading as t\n",
    "import importlib\nm = importlib.import_module('socket')\n",
    "class C:\n    def m(self):\n        from subprocess import run\n",
    "from trustpatrol.common.runtime import bus\n",
    "from trustpatrol.deploy.launcher import launch\n",
    "from ...deploy import launcher\n",
    "import importlib.resources\nDATA = importlib.resources.files('trustpatrol.deploy.scenarios')\n",
], ids=["time", "from-time", "in-function", "type-checking", "alias", "import_module", "method", "runtime",
        "deploy", "relative", "resources"])
def test_the_purity_check_notices_a_bad_import(source: str) -> None:
    problems = purity_problems(_imports("trustpatrol.common.model.graph", source))
    assert len(problems) == 1, problems


def test_the_purity_check_lets_pure_imports_pass() -> None:
    source = ("import math\nfrom collections.abc import Mapping\nimport numpy as np\n"
              "from trustpatrol.common.model import a\nfrom . import b\n")
    assert purity_problems(_imports("trustpatrol.common.model.graph", source)) == []
    assert purity_problems(_imports("trustpatrol.deploy.launcher", "import asyncio\nimport time\n")) == []


def test_relative_imports_resolve_against_the_package() -> None:
    assert [i.target for i in _imports("trustpatrol.common.model.graph", "from . import a\nfrom .b import x\n")] == [
        "trustpatrol.common.model.a", "trustpatrol.common.model.b"]
    assert [i.target for i in _imports("trustpatrol.common.model", "from . import a\n", is_package=True)] == [
        "trustpatrol.common.model.a"]
    assert [i.target for i in _imports("trustpatrol.common.model.graph", "from ..wire import keys\n")] == [
        "trustpatrol.common.wire.keys"]


@pytest.mark.parametrize(("module", "target", "allowed"), [
    ("trustpatrol.common.wire.keys", "trustpatrol.common.model.graph", True),
    ("trustpatrol.common.model.graph", "trustpatrol.common.wire.keys", False),
    ("trustpatrol.common.runtime.bus", "trustpatrol.common.wire.keys", True),
    ("trustpatrol.common.wire.keys", "trustpatrol.common.runtime.bus", False),
    ("trustpatrol.agents.core.patrol", "trustpatrol.common.wire.keys", True),
    ("trustpatrol.agents.core.patrol", "trustpatrol.common.runtime.bus", False),
    ("trustpatrol.agents.core.patrol", "trustpatrol.authority.core.records", False),
    ("trustpatrol.authority.core.records", "trustpatrol.agents.core.patrol", False),
    ("trustpatrol.agents.process", "trustpatrol.agents.core.patrol", True),
    ("trustpatrol.agents.process", "trustpatrol.common.runtime.bus", True),
    ("trustpatrol.agents.process", "trustpatrol.authority.core.records", False),
    ("trustpatrol.agents.process", "trustpatrol.deploy.summary", False),
    ("trustpatrol.deploy.inprocess", "trustpatrol.authority.core.records", True),
    ("trustpatrol.deploy.launcher", "trustpatrol.experiments.runner", False),
    ("trustpatrol.deploy.launcher", "trustpatrol.cli", False),
    ("trustpatrol.experiments.runner", "trustpatrol.deploy.launcher", True),
    ("trustpatrol.experiments.cli", "trustpatrol.cli", False),
    ("trustpatrol.experiments.cli", "trustpatrol", False),
    ("trustpatrol.cli", "trustpatrol.experiments.cli", True),
    ("trustpatrol.api", "trustpatrol.deploy.inprocess", True),
])
def test_the_layer_check(module: str, target: str, allowed: bool) -> None:
    problems = layer_problems([Import(module, target, 1, False)])
    assert (problems == []) == allowed, problems


def test_the_circle_check_finds_a_circle_through_a_function_and_a_type_only_import() -> None:
    a = _imports("trustpatrol.common.model.a", "def f():\n    from trustpatrol.common.model import b\n")
    b = _imports("trustpatrol.common.model.b",
                 "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from trustpatrol.common.model.a import X\n")
    graph = _imports("trustpatrol.common.model.graph", "from trustpatrol.common.model import a\n")
    assert b[-1].type_only
    assert circles(a + b + graph) == [["trustpatrol.common.model.a", "trustpatrol.common.model.b"]]
    assert circles(a + graph) == []


def test_the_size_check() -> None:
    big_class = "class A:\n" + "    x = 1\n" * MAX_CLASS_LINES
    assert len(size_problems("m", big_class)) == 1
    assert size_problems("m", "class A:\n" + "    x = 1\n" * (MAX_CLASS_LINES - 1)) == []
    assert len(size_problems("m", "x = 1\n" * (MAX_MODULE_LINES + 1))) == 1
    assert len(module_size_problems("m", "x = 1\n" * (MAX_MODULE_LINES + 1))) == 1
    assert module_size_problems("m", "x = 1\n" * MAX_MODULE_LINES) == []
    assert module_size_problems("m", "class A:\n" + "    x = 1\n" * MAX_CLASS_LINES) == []  # classes: pure only
