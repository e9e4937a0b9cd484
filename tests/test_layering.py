"""The layering rules of docs/architecture.md, checked on the source: imports one way (imports
inside functions count), GDAL bindings only in ``io/``, no overlong function outside kernels/."""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parent.parent / "src"
PACKAGE = SRC / "tinbuild"
GDAL_BINDINGS = {"fiona", "pyogrio", "rasterio", "laspy"}
MAX_FUNCTION_LINES = 120

#: The read side (issue 10): none of these may sit on an import cycle.
READ_SIDE = {
    "tinbuild.io.readers",
    "tinbuild.io.points",
    "tinbuild.io.text",
    "tinbuild.io.lidar",
    "tinbuild.io.vector_in",
    "tinbuild.io.lines_in",
    "tinbuild.trim",
    "tinbuild.breaklines",
}

#: Functions longer than the limit that the pipeline rewrite of issue 10 is splitting; the list
#: only shrinks.
KNOWN_LONG = {
    "tinbuild.cli.main._plan",
    "tinbuild.cli.main._run",
    "tinbuild.io.raster_out.write_dem",
    "tinbuild.tin.triangulate",
}


def _modules() -> dict[str, Path]:
    out = {}
    for path in PACKAGE.rglob("*.py"):
        name = ".".join(path.relative_to(SRC).with_suffix("").parts)
        out[name.removesuffix(".__init__")] = path
    return out


def _imports(path: Path) -> set[str]:
    """Every absolute module name imported anywhere in the file (``from a import b`` gives
    both ``a`` and ``a.b``: b may be a module)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
            names.update(f"{node.module}.{a.name}" for a in node.names)
    return names


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {m: {d for d in _imports(p) if d in modules and d != m} for m, p in modules.items()}


def _reaches(graph: dict[str, set[str]], start: str) -> set[str]:
    seen: set[str] = set()
    todo = list(graph[start])
    while todo:
        m = todo.pop()
        if m not in seen:
            seen.add(m)
            todo.extend(graph[m])
    return seen


def test_the_import_graph_sees_imports_inside_functions():
    # the CLI imports the readers inside a function body only
    assert "tinbuild.io.readers" in _graph()["tinbuild.cli.main"]


def test_no_import_cycle_through_the_read_side():
    graph = _graph()
    on_cycles = {m for m in READ_SIDE if m in _reaches(graph, m)}
    assert on_cycles == set()


def test_the_format_readers_do_not_import_the_merging_reader():
    graph = _graph()
    for m in ("tinbuild.io.text", "tinbuild.io.lidar", "tinbuild.io.vector_in"):
        assert "tinbuild.io.readers" not in _reaches(graph, m), m
        assert "tinbuild.io.points" in graph[m], m


def test_only_io_imports_the_gdal_bindings():
    offenders = {}
    for name, path in _modules().items():
        used = {n.split(".")[0] for n in _imports(path)} & GDAL_BINDINGS
        if used and not name.startswith("tinbuild.io."):
            offenders[name] = sorted(used)
    assert offenders == {}


def test_trim_and_breaklines_do_not_import_io():
    graph = _graph()
    for m in ("tinbuild.trim", "tinbuild.breaklines"):
        assert not any(d.startswith("tinbuild.io") for d in _reaches(graph, m)), m


def _code_lines(node: ast.FunctionDef, lines: list[str]) -> int:
    """Lines of a function without its docstring (blank and comment lines count)."""
    first = node.body[0]
    doc = set()
    if isinstance(first, ast.Expr) and isinstance(getattr(first, "value", None), ast.Constant):
        if isinstance(first.value.value, str):
            doc = set(range(first.lineno, first.end_lineno + 1))
    return sum(1 for n in range(node.lineno, node.end_lineno + 1) if n not in doc)


def test_no_function_outside_the_kernels_is_longer_than_the_limit():
    long = {}
    for name, path in _modules().items():
        if name.startswith("tinbuild.kernels"):
            continue
        text = path.read_text()
        lines = text.splitlines()
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = _code_lines(node, lines)
                if n > MAX_FUNCTION_LINES and f"{name}.{node.name}" not in KNOWN_LONG:
                    long[f"{name}.{node.name}"] = n
    assert long == {}


def test_the_length_count_excludes_only_the_docstring():
    source = 'def f():\n    """doc\n    more"""\n    # note\n\n    return 1\n'
    node = ast.parse(source).body[0]
    assert _code_lines(node, source.splitlines()) == 4
