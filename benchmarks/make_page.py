"""Make docs/results.md, the page of benchmark results, from benchmarks/results/*.json.

    python benchmarks/make_page.py            # the page and its plots (docs/img/results/)
    python benchmarks/make_page.py --check    # exit 1 if docs/results.md is not what the
                                              # results make (tests/test_results_page.py)

Each benchmark run with ``--json`` (see benchmarks/_results.py) leaves one results file; this
script writes one section per file: when, where and how loaded it was measured, the command
that reruns it, then per group a table (every record: seconds, the ratio to the row's
reference tool of the same case, memory, the benchmark's other figures) and a plot of those
ratios. Nothing on the page is typed by hand: rerun the benchmark, then this script.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
RESULTS = os.path.join(HERE, "results")
PAGE = os.path.join(ROOT, "docs", "results.md")
IMAGES = os.path.join(ROOT, "docs", "img", "results")

#: Title and one paragraph for each benchmark, in the page's order (others follow, by name).
ABOUT = {
    "engine": ("Triangulation engine against Triangle, CGAL, scipy and startinpy",
               "`benchmarks/bench_engine.py`: one call of each tool on the same points, each "
               "tool in its own process (memory: the peak added during the call); tinbuild "
               "with two threads and with one (`tinbuild_1thread`, what a tile runs)."),
    "dem": ("DEMs against gdal_grid and scipy",
            "`benchmarks/bench_dem.py`: random points on a smooth surface over a 10 km square, "
            "the same grid for every tool. *command*: `tinbuild points.csv -o dem.tif` against "
            "`gdal_grid -a linear:radius=0`, whole processes; *in-process*: "
            "`triangulate` + `rasterize` against scipy's `LinearNDInterpolator`."),
    "constrain": ("Breaklines against Triangle's constrained Delaunay triangulation",
                  "`benchmarks/bench_constrain.py`: points in the unit square with non-crossing "
                  "contour-like polylines among them; tinbuild `triangulate(pts, segments=...)` "
                  "against Triangle's `pc`, same process, best of the repeats; the same "
                  "triangle count is asserted."),
    "tiles": ("A lidar collection: tiles against one merged run",
              "`benchmarks/bench_tiles.py`: a synthetic collection of LAZ files to a 1 m DEM, "
              "one TIN of everything against `--each -j 2`; memory is the largest process of "
              "the whole process tree (psutil), also per point; every cell is compared "
              "(`cells differ`: cells that differ or that no tile or two tiles cover)."),
    "tiles_big": ("A collection too large for one TIN: the batch alone",
                  "`benchmarks/bench_tiles.py --no-merged`: the same synthetic collection, "
                  "too large for the one-TIN run on this machine (24 GB), to 1 m DEM tiles "
                  "and a mosaic (`--mosaic`); throughput is points per second of wall time per "
                  "core. The anchor is streaming Delaunay (Isenburg, Liu, Shewchuk, Snoeyink "
                  "2006): 0.5 billion lidar points (the Neuse river basin, 11.2 GB) into a TIN "
                  "in 48 minutes with 70 MB of memory, on a 2006 laptop."),
}  # fmt: skip


def load(folder: str = RESULTS) -> list[dict]:
    runs = []
    for name in sorted(os.listdir(folder)) if os.path.isdir(folder) else []:
        if name.endswith(".json"):
            with open(os.path.join(folder, name), encoding="utf-8") as fh:
                runs.append(json.load(fh))
    order = list(ABOUT)
    return sorted(runs, key=lambda r: (order.index(r["bench"]) if r["bench"] in order
                                       else len(order), r["bench"]))  # fmt: skip


def _fmt(value) -> str:
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return f"{value:,}"
    if isinstance(value, float):
        return f"{value:,.3f}" if abs(value) < 10 else f"{value:,.1f}"
    return str(value)


def _groups(records: list[dict]) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for r in records:
        out.setdefault(r["group"], []).append(r)
    return out


def _ratio(record: dict, rows: list[dict]) -> float | None:
    ref = next((r for r in rows if r["case"] == record["case"] and r["tool"] == record["ref"]),
               None)  # fmt: skip
    if ref is None or not ref["seconds"] or record["seconds"] is None:
        return None
    return record["seconds"] / ref["seconds"]


BASE = ("group", "case", "tool", "seconds", "memory_mb", "ref")


def table(rows: list[dict]) -> list[str]:
    extra = []
    for r in rows:
        extra += [k for k in r if k not in BASE and k not in extra]
    refs = sorted({r["ref"] for r in rows})
    head = ["case", "tool", "seconds", f"× {refs[0]}" if len(refs) == 1 else "× reference"]
    memory = any(r["memory_mb"] is not None for r in rows)
    head += ["memory MB"] * memory + [k.replace("_", " ") for k in extra]
    lines = ["| " + " | ".join(head) + " |",
             "|" + "|".join(["---", "---"] + ["---:"] * (len(head) - 2)) + "|"]  # fmt: skip
    for r in rows:
        ratio = _ratio(r, rows)
        cells = [r["case"], f"**{r['tool']}**" if r["tool"] == "tinbuild" else r["tool"],
                 _fmt(r["seconds"]), "–" if ratio is None else f"{ratio:.2f}×"]  # fmt: skip
        if len(refs) > 1 and ratio is not None:
            cells[-1] += f" ({r['ref']})"
        cells += [_fmt(r["memory_mb"])] * memory + [_fmt(r.get(k)) for k in extra]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def plot(rows: list[dict], path: str, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = list(dict.fromkeys(r["case"] for r in rows))
    tools = list(dict.fromkeys(r["tool"] for r in rows))
    fig, ax = plt.subplots(figsize=(8, 0.5 + 0.32 * len(cases) * len(tools)))
    y, labels, ticks = 0.0, [], []
    colours = plt.get_cmap("tab10")
    for case in cases:
        for k, tool in enumerate(tools):
            r = next((r for r in rows if r["case"] == case and r["tool"] == tool), None)
            ratio = None if r is None else _ratio(r, rows)
            if ratio is None:
                continue
            ax.barh(y, ratio, color=colours(k % 10), height=0.8)
            ax.text(ratio, y, f" {ratio:.2f}×", va="center", fontsize=7)
            ticks.append(y)
            labels.append(f"{case} · {tool}")
            y += 1
        y += 0.6
    ax.axvline(1.0, color="black", lw=0.8)
    ax.set_yticks(ticks, labels, fontsize=7)
    ax.invert_yaxis()
    ax.set_xlabel("seconds ÷ the reference tool's seconds on the same case (smaller is faster)")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def render(runs: list[dict]) -> tuple[str, list[tuple[str, list[dict], str]]]:
    """The page's markdown and the plots it links to (file name, rows, title)."""
    out = ["# Benchmark results", "",
           "<!-- made by benchmarks/make_page.py from benchmarks/results/*.json: do not edit; "
           "rerun the benchmark with --json, then the script -->", "",
           "Every table below is one run of a benchmark script with `--json`, every row of a "
           "case measured side by side in that run, so the ratios (to the tool named in the "
           "column head) are what to read: on this 2-core machine the load of other work moves "
           "the seconds of a whole run, and it is given with each. Timings are never tests. "
           "The story behind the numbers, older runs and the other benchmark scripts: "
           "[benchmark notes](benchmarks.md).", ""]  # fmt: skip
    plots = []
    for run in runs:
        title, about = ABOUT.get(run["bench"], (run["bench"], ""))
        m = run["machine"]
        out += [f"## {title}", ""] + ([about, ""] if about else [])
        load = f"load average {run['load_before']:.2f} before, {run['load_after']:.2f} after"
        out += [f"Measured {run['started']} at commit `{run['commit']}` on {m['cores']} cores "
                f"({m['cpu']}), Python {m['python']}; {load}. Rerun: `{run['command']}`.",
                ""]  # fmt: skip
        if run.get("note"):
            out += [run["note"], ""]
        groups = _groups(run["records"])
        for group, rows in groups.items():
            if len(groups) > 1:
                out += [f"### {group}", ""]
            out += table(rows) + [""]
            if any(_ratio(r, rows) is not None and r["tool"] != r["ref"] for r in rows):
                name = f"{run['bench']}_{group}.png".replace(" ", "_")
                plots.append((name, rows, f"{title}: {group}"))
                out += [f"![{title}, {group}: ratios](img/results/{name})", ""]
    return "\n".join(out).rstrip() + "\n", plots


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only compare the page")
    args = parser.parse_args(argv)
    text, plots = render(load())
    if args.check:
        with open(PAGE, encoding="utf-8") as fh:
            same = fh.read() == text
        if not same:
            print("docs/results.md is not what benchmarks/results/*.json make: run "
                  "python benchmarks/make_page.py", file=sys.stderr)  # fmt: skip
        return 0 if same else 1
    os.makedirs(IMAGES, exist_ok=True)
    for name, rows, title in plots:
        plot(rows, os.path.join(IMAGES, name), title)
    with open(PAGE, "w", encoding="utf-8") as fh:
        fh.write(text)
    print(f"wrote {PAGE} and {len(plots)} plots", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
