"""The code's shape, checked: imports go one way with no cycle (imports inside functions
counted), only io/ touches the GDAL and lidar bindings, and no function is too long."""

import ast
import os

import pytest

SRC = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "src")
PKG = os.path.join(SRC, "tinbuild")
BINDINGS = {"fiona", "pyogrio", "rasterio", "laspy", "lazrs"}


def _modules() -> dict[str, str]:
    out = {}
    for folder, _, files in os.walk(PKG):
        for name in files:
            if name.endswith(".py"):
                path = os.path.join(folder, name)
                rel = os.path.relpath(path, SRC)[:-3].replace(os.sep, ".")
                out[rel.removesuffix(".__init__")] = path
    return out


MODULES = _modules()


def _imports(module: str) -> set[str]:
    """Every module this one imports, at any place (functions included)."""
    with open(MODULES[module], encoding="utf-8") as fh:
        tree = ast.parse(fh.read())
    found = set()
    package = module if MODULES[module].endswith("__init__.py") else module.rpartition(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(parts + ([base] if base else []))
            found.add(base)
            for alias in node.names:  # "from tinbuild.io import text" imports a module
                if f"{base}.{alias.name}" in MODULES:
                    found.add(f"{base}.{alias.name}")
    return found


def _graph() -> dict[str, set[str]]:
    return {m: {i for i in _imports(m) if i in MODULES and i != m} for m in MODULES}


def _cycles(graph) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_cycle():
    assert _cycles(_graph()) == []


def test_a_cycle_would_be_found():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def _layer(module: str) -> str:
    if module == "tinbuild._warm":
        return "build"  # the wheel's build step: runs the command and the Python API
    parts = module.split(".")
    if len(parts) > 1 and parts[1] in ("cli", "collection", "io", "kernels"):
        return parts[1]
    if module in ("tinbuild.pipeline", "tinbuild.outputs", "tinbuild.job", "tinbuild.report"):
        return "pipeline"
    if module in ("tinbuild", "tinbuild.errors", "tinbuild.formats", "tinbuild._jit",
                  "tinbuild._shipped"):  # fmt: skip
        return "base"
    return "core"


#: Which layers each layer may import (base: errors, formats, _jit, the package's lazy table).
ALLOWED = {
    "build": {"cli", "collection", "pipeline", "io", "core", "kernels", "base"},
    "cli": {"cli", "collection", "pipeline", "base"},
    "collection": {"collection", "pipeline", "io", "core", "kernels", "base"},
    "pipeline": {"pipeline", "io", "core", "base"},
    "io": {"io", "core", "kernels", "base"},
    "core": {"core", "kernels", "base"},
    "kernels": {"kernels", "base"},
    "base": {"base"},
}


def test_imports_go_one_way():
    wrong = [
        f"{m} ({_layer(m)}) imports {i} ({_layer(i)})"
        for m, deps in _graph().items()
        for i in deps
        if _layer(i) not in ALLOWED[_layer(m)]
    ]
    assert wrong == []


def test_only_io_touches_the_bindings():
    wrong = [
        f"{m} imports {i}"
        for m in MODULES
        if _layer(m) != "io"
        for i in _imports(m)
        if i.split(".")[0] in BINDINGS
    ]
    assert wrong == []


def _code_lines(fn) -> int:
    """Lines of a function, its docstring not counted."""
    lines = fn.end_lineno - fn.lineno + 1
    body = fn.body
    if body and isinstance(body[0], ast.Expr) and isinstance(getattr(body[0], "value", None),
                                                             ast.Constant):  # fmt: skip
        if isinstance(body[0].value.value, str):
            lines -= body[0].end_lineno - body[0].lineno + 1
    return lines


@pytest.mark.parametrize("module", sorted(MODULES))
def test_functions_are_short(module):
    layer = _layer(module)
    if layer == "kernels":
        return
    limit = 80 if layer == "cli" else 120
    with open(MODULES[module], encoding="utf-8") as fh:
        tree = ast.parse(fh.read())
    long = [
        f"{node.name} ({_code_lines(node)} lines)"
        for node in ast.walk(tree)
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and _code_lines(node) > limit
    ]
    assert long == [], f"longer than {limit} lines"


def test_readers_and_writers_do_not_import_each_other():
    """io/read/ turns files into points and lines, io/write/ turns results into files: neither
    imports the other (what both need lives in io/ itself or below it)."""
    wrong = [
        f"{m} imports {i}"
        for m, deps in _graph().items()
        for i in deps
        for a, b in (("read", "write"), ("write", "read"))
        if m.startswith(f"tinbuild.io.{a}.") and i.startswith(f"tinbuild.io.{b}")
    ]
    assert wrong == []
    assert any(m.startswith("tinbuild.io.read.") for m in MODULES)
    assert any(m.startswith("tinbuild.io.write.") for m in MODULES)
