"""The package's layout as its architecture: the import graph of ``asmwarp/`` and ``kernels/``
(installed as ``asmwarp.kernels``), read with the standard library's ``ast``, has no cycle, no
private name crosses a module, and only ``kernels/`` launches device code; no module is longer
than ``MAX_FILE_LINES`` and no function than ``MAX_FUNCTION_LINES``."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = {"asmwarp": ROOT / "asmwarp", "asmwarp.kernels": ROOT / "kernels"}


def module_files() -> dict[str, Path]:
    """Dotted module name -> source file, for every module of both packages."""
    mods = {}
    for package, folder in PACKAGES.items():
        for path in sorted(folder.rglob("*.py")):
            parts = [p for p in path.relative_to(folder).with_suffix("").parts if p != "__init__"]
            mods[".".join([package, *parts])] = path
    return mods


def resolve(module: str, path: Path, node: ast.ImportFrom) -> str:
    """The absolute module an ``ImportFrom`` in ``module`` (file ``path``) names."""
    if not node.level:
        return node.module or ""
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    base = package[: len(package) - node.level + 1]
    return ".".join(base + ([node.module] if node.module else []))


def import_graph(mods: dict[str, Path]) -> tuple[dict[str, set[str]], list[tuple[str, str, str]]]:
    """Module -> the package modules it imports (at any depth of its code: imports inside
    functions count), and every (importer, module, name) that imports a private name."""
    edges: dict[str, set[str]] = {m: set() for m in mods}
    private = []
    for module, path in mods.items():
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                edges[module].update(a.name for a in node.names if a.name in mods)
            elif isinstance(node, ast.ImportFrom):
                source = resolve(module, path, node)
                if source not in mods:
                    continue
                for alias in node.names:
                    if f"{source}.{alias.name}" in mods:  # from package import module
                        edges[module].add(f"{source}.{alias.name}")
                    else:
                        edges[module].add(source)
                        if alias.name.startswith("_") and not alias.name.startswith("__"):
                            private.append((module, source, alias.name))
    for module in edges:
        edges[module].discard(module)
    return edges, private


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(edges[v]):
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

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return found


def test_the_reference_graph_finds_a_planted_cycle_and_private_import(tmp_path):
    """The checker itself, on a three-module package whose cycle and private import are known."""
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from pkg.b import thing\n")
    (pkg / "b.py").write_text("def f():\n    from . import c\n\nthing = 1\n")
    (pkg / "c.py").write_text("from .a import _hidden\n")
    mods = {"pkg": pkg / "__init__.py", **{f"pkg.{n}": pkg / f"{n}.py" for n in "abc"}}
    edges, private = import_graph(mods)
    assert edges["pkg.b"] == {"pkg.c"}  # an import inside a function is an edge too
    assert cycles(edges) == [["pkg.a", "pkg.b", "pkg.c"]]
    assert private == [("pkg.c", "pkg.a", "_hidden")]


@pytest.fixture(scope="module")
def graph():
    mods = module_files()
    assert "asmwarp.kernels.rollout" in mods and "asmwarp.cli" in mods
    return mods, *import_graph(mods)


def test_the_import_graph_has_no_cycle(graph):
    _, edges, _ = graph
    assert cycles(edges) == []


def test_no_private_name_crosses_a_module(graph):
    _, _, private = graph
    assert private == []


def test_kernels_import_nothing_of_the_host_driver(graph):
    """Device code is a leaf: ``kernels/`` imports only itself (and Warp, numpy)."""
    mods, edges, _ = graph
    host = {m for m in mods if not m.startswith("asmwarp.kernels")}
    assert {m: sorted(edges[m] & host) for m in mods if m.startswith("asmwarp.kernels") and edges[m] & host} == {}


def test_only_kernels_launch_device_code(graph):
    """``wp.launch`` (and ``wp.launch_tiled``) appear in ``kernels/`` alone."""
    mods, _, _ = graph
    launching = []
    for module, path in mods.items():
        if module.startswith("asmwarp.kernels"):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if (isinstance(node, ast.Attribute) and node.attr in ("launch", "launch_tiled")
                    and isinstance(node.value, ast.Name) and node.value.id == "wp"):
                launching.append(f"{module}:{node.lineno}")
    assert launching == []


MAX_FILE_LINES = 600
"""Longest module of either package [lines] (issue 32: files cut by role)."""
MAX_FUNCTION_LINES = 80
"""Longest function of either package, its docstring included [lines]: host code, Warp kernels
and their factories alike (the kernels take the model and the worlds as structs, so their
signatures are a line)."""


def test_no_module_is_over_its_length(graph):
    mods, _, _ = graph
    long = {m: n for m, path in mods.items() if (n := len(path.read_text().splitlines())) > MAX_FILE_LINES}
    assert long == {}


def test_no_function_is_over_its_length(graph):
    mods, _, _ = graph
    long = {}
    for module, path in mods.items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                length = node.end_lineno - node.lineno + 1
                if length > MAX_FUNCTION_LINES:
                    long[f"{module}.{node.name}"] = length
    assert long == {}
