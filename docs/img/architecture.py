"""Draw docs/img/architecture.png, the picture of docs/architecture.md, from the code itself.

Run from the repository root: ``python docs/img/architecture.py``. Two panels:

- the layers, top to bottom (``tests/test_layers.py`` classifies the modules and says which
  layer may import which), each with its modules, and every import between two layers of the
  real import graph as an arrow labelled with how many imports it carries: they all point down;
- the flow of one run: the pipeline's named steps (``tinbuild.pipeline.STEPS``) in order, each
  with the tinbuild modules its function refers to (its own imports and the module-level names
  it uses), read from ``pipeline.py``'s syntax tree.
"""

import ast
import importlib.util
import os
from collections import Counter

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import FancyBboxPatch  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.normpath(os.path.join(HERE, "..", ".."))
ORDER = ["build", "cli", "collection", "pipeline", "io", "core", "kernels", "base"]
WHAT = {
    "build": "the wheel's warm-up",
    "cli": "the click command",
    "collection": "tiles, bins and index, certificates, mosaic",
    "pipeline": "Job -> run -> Result, outputs, report",
    "io": "read/ (inputs)   write/ (outputs)",
    "core": "TIN, trimming, grid, rasterising, contours",
    "kernels": "numba kernels: sort, sweep, flips, predicates",
    "base": "errors, formats, _jit, _shipped",
}


def _layers_module():
    spec = importlib.util.spec_from_file_location(
        "layers", os.path.join(ROOT, "tests", "test_layers.py")
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def layer_edges():
    layers = _layers_module()
    members = {name: [] for name in ORDER}
    for m in sorted(layers.MODULES):
        members[layers._layer(m)].append(m)
    edges = Counter()
    for m, deps in layers._graph().items():
        for i in deps:
            a, b = layers._layer(m), layers._layer(i)
            if a != b:
                edges[a, b] += 1
    return members, edges


def step_modules() -> list[tuple[str, list[str]]]:
    path = os.path.join(ROOT, "src", "tinbuild", "pipeline.py")
    tree = ast.parse(open(path, encoding="utf-8").read())
    names = {}
    for node in tree.body:
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("tinbuild"):
            for alias in node.names:
                names[alias.asname or alias.name] = node.module
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("tinbuild"):
                    names[alias.asname or alias.name] = alias.name
    functions = {n.name: n for n in tree.body if isinstance(n, ast.FunctionDef)}
    steps = next(n.value for n in tree.body if isinstance(n, ast.Assign)
                 and getattr(n.targets[0], "id", "") == "STEPS")  # fmt: skip
    out = []
    for elt in steps.elts:
        used, seen, todo = set(), set(), [elt.id]
        while todo:  # the step's function and the module's functions it calls, transitively
            fn = functions[todo.pop()]
            seen.add(fn.name)
            for node in ast.walk(fn):
                if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("tinbuild"):
                    used.add(node.module)
                elif isinstance(node, ast.Name) and node.id in names:
                    used.add(names[node.id])
                elif isinstance(node, ast.Name) and node.id in functions and node.id not in seen:
                    if node.id not in (e.id for e in steps.elts):
                        todo.append(node.id)
        short = sorted({u.removeprefix("tinbuild.") for u in used} - {"errors", "formats"})
        out.append((elt.id, short))
    return out


def _box(ax, x, y, w, h, text, colour, size=9):
    ax.add_patch(FancyBboxPatch((x, y), w, h, boxstyle="round,pad=0.02,rounding_size=0.08",
                                fc=colour, ec="#333333", lw=1))  # fmt: skip
    ax.text(x + w / 2, y + h / 2, text, ha="center", va="center", fontsize=size)


def draw(path: str) -> None:
    members, edges = layer_edges()
    fig, (left, right) = plt.subplots(
        1, 2, figsize=(13, 7.5), gridspec_kw={"width_ratios": [1.15, 1]}
    )
    for ax in (left, right):
        ax.set_axis_off()
    n = len(ORDER)
    ys = {name: (n - 1 - k) * 1.0 for k, name in enumerate(ORDER)}
    for name in ORDER:
        count = len(members[name])
        _box(
            left,
            0,
            ys[name],
            4.2,
            0.62,
            f"{name}  ({count} module{'s' if count != 1 else ''})\n{WHAT[name]}",
            "#dbe8f5",
        )
    for (a, b), count in sorted(edges.items(), key=lambda e: (ORDER.index(e[0][0]), e[0][1])):
        down = ORDER.index(b) > ORDER.index(a)
        x = 4.4 + 0.42 * ORDER.index(a) + 0.13 * (ORDER.index(b) - ORDER.index(a))
        colour = "#2b6cb0" if down else "red"
        left.annotate("", xy=(x, ys[b] + 0.62), xytext=(x, ys[a]),
                      arrowprops={"arrowstyle": "->", "color": colour,
                                  "lw": 0.6 + 0.25 * min(count, 12) ** 0.5})  # fmt: skip
        mid = (ys[a] + ys[b] + 0.62) / 2
        left.text(x, mid, str(count), ha="center", va="center", fontsize=6, color=colour,
                  rotation=90, bbox={"fc": "white", "ec": "none", "pad": 0.3})  # fmt: skip
    left.set_xlim(-0.1, 8.4)
    left.set_ylim(-0.3, n)
    total = sum(edges.values())
    left.set_title(f"Layers: {total} imports between layers, every one downwards", fontsize=11)

    steps = step_modules()
    for k, (name, used) in enumerate(steps):
        y = (len(steps) - 1 - k) * 0.9
        _box(right, 0, y, 1.6, 0.55, name, "#fde7c8", size=10)
        lines, line = [], ""
        for u in used:  # wrapped by hand at about 60 characters
            if line and len(line) + len(u) > 60:
                lines.append(line)
                line = ""
            line = f"{line}, {u}" if line else u
        text = "\n".join(lines + [line]) if line else "-"
        right.text(1.8, y + 0.27, text, va="center", fontsize=7.5)
        if k:
            right.annotate("", xy=(0.8, y + 0.55), xytext=(0.8, y + 0.9),
                           arrowprops={"arrowstyle": "->", "lw": 1.2})  # fmt: skip
    right.set_xlim(-0.1, 6.5)
    right.set_ylim(-0.3, len(steps) * 0.9)
    right.set_title("One run: Job -> run(job) -> Result, its steps and the modules each uses",
                    fontsize=11)  # fmt: skip
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    draw(os.path.join(HERE, "architecture.png"))
    print("wrote", os.path.join(HERE, "architecture.png"))
