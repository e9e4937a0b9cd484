"""Compile every kernel of tinbuild into a numba cache folder: what the wheel ships.

    python -m tinbuild._warm --into FOLDER [--jobs 2]    (the build runs it; see setup.py)

The kernels are typed by use (numba compiles a kernel for the argument types it is called
with), so the warm-up runs the command itself, with every kernel forced compiled
(``TINBUILD_KERNELS=numba``), on made-up data through every path that reaches a kernel: text,
LAS and LAZ input, every output kind (but DXF: its writer has no kernel), DEMs with their
derived rasters, contours, breaklines, clipping, trimming, duplicates and tolerance,
``--value``, ``--verify``, tiles, ``--flatten``, ``--base`` (a level and a raster); at 20,000
points (the strips and the zipper) and below (the single sweep). The entries land in
``FOLDER/<the source file's folder in the package>/`` with numba's own file names
(:mod:`tinbuild._shipped` reads them there).

Every kernel must come out compiled: :func:`unshipped` names each :class:`~tinbuild._jit.Kernel`
of the package that the runs did not compile (an inlined kernel counts when a compiled kernel
calls it). The build fails on any, and ``tests/test_shipped_kernels.py`` fails naming them, so
a new kernel is never compiled silently on a user's first run: a kernel reached by no job here
needs a run that reaches it (:data:`PARTS`).
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import pkgutil
import subprocess
import sys
import tempfile
import time

#: The command lines the warm-up runs (``{d}``: its data folder), in three parts: the engine
#: first (every other run needs it, and loads it from the folder then), then the other two at
#: once, in two processes (``--jobs``). Each run reaches kernels the others do not; together,
#: with :func:`api_runs`, they compile every kernel of the package (checked).
PARTS = {
    "engine": (
        # the engine at 30,000 points (strips, zipper, ties on two threads), the text
        # parser, the GeoPackage writer
        "{d}/p.csv -o {d}/t.gpkg",
    ),
    "rasters": (
        # a DEM of more than one window (4.2 million cells)
        "{d}/p.csv -o {d}/big.tif --res 0.9",
        # the DEM and its derived rasters, float64, overviews, the ASCII grid
        "{d}/p.csv -o {d}/d.tif --res 20 --also slope,aspect,hillshade --overviews",
        "{d}/p.csv -o {d}/d64.tif --res 25 -t float64",
        "{d}/p.csv -o {d}/d.asc --res 40",
        # LAS (the lidar reader); below the strips (one sweep), --value, duplicates
        "{d}/p.las -o {d}/l.tif --res 20",
        "{d}/s.csv -o {d}/s.tif --res 10 --value v --duplicates min",
        # tiles: bins, certificates, mosaics
        "{d}/p.csv -o {d}/tile_{{tile}}.tif --res 20 --tap --tile-size 700 --mosaic {d}/m.vrt",
        # tiles around a lake and a bay: the shores' flood, discs and facing hull edges that
        # the index names and the certificate checks point by point (a 1 m buffer)
        "{d}/h.csv -o {d}/h_{{tile}}.tif --res 20 --tap --tile-size 500",
        "{d}/h.csv -o {d}/hb_{{tile}}.tif --res 20 --tap --tile-size 150 --buffer 1",
        # a raster as input (its cells as points, in column order), simplified to a tolerance
        "{d}/d.tif --band 1 -o {d}/rs.gpkg --z-tolerance 0.5",
        # scattered points simplified to a budget, then a DEM of the simplified TIN
        "{d}/p.csv -o {d}/mp.tif --res 20 --max-points 2000",
        # hydro-flattening: the water's level from the lowest ground along its shore
        "{d}/s.csv -o {d}/w.tif --res 10 --flatten {d}/water.geojson --concavity auto",
        # volumes against a raster base (its cells clipped to each triangle), dz
        "{d}/s.csv -o {d}/v.tif --res 10 --base {d}/base.tif --also dz",
    ),
    "vectors": (
        # LAZ, duplicates merged by value, the shapefile writer, contours
        "{d}/p.laz -o {d}/l.shp --duplicates mean --contours 0.5",
        # the other vector writers, verification, report, trimming
        "{d}/p.csv -o {d}/t.shp --contours 0.25 --verify --report {d}/r.json --max-edge 80",
        "{d}/p.csv -o {d}/t.geojson --concavity auto",
        "{d}/p.csv -o {d}/t.fgb --max-edge auto",
        # LandXML and the meshes
        "{d}/p.csv -o {d}/t.xml -o {d}/t.ply -o {d}/t.obj -o {d}/t.2dm",
        # below the strips; duplicates and a tolerance; --value
        "{d}/s.csv -o {d}/s.gpkg --tolerance 0.5 --duplicates max",
        "{d}/s.csv -o {d}/s2.gpkg --duplicates last --value v --contours 1",
        # breaklines (hard and soft), clipping, breakline z from the surface
        "{d}/s.csv -o {d}/b.gpkg -o {d}/b.tif --res 10 --breaklines {d}/hard.geojson "
        "--soft-breaklines {d}/soft.geojson --clip {d}/clip.geojson --verify",
        "{d}/s.csv -o {d}/b2.shp --breaklines {d}/flat.geojson --breakline-z surface --contours 1",
        "{d}/p.las -o {d}/lt_{{tile}}.gpkg --tile-size 1000",
        # volumes against a level, by polygon (their exact sums); not DXF: its writer has no
        # kernel, and ezdxf is not in the build's environment
        "{d}/s.csv -o {d}/va.gpkg --base 5.5 --volume-areas {d}/clip.geojson",
        # volumes in tiles: each tile's exact parts of the sums
        "{d}/s.csv -o {d}/vt_{{tile}}.gpkg --tile-size 250 --base 5.5",
        # tiles with the options of the whole collection: the index's chains of --tolerance,
        # --value in the store, the first pass of --max-edge auto, the peel's reach (no
        # --preview: the build has no matplotlib)
        "{d}/s.csv -o {d}/st_{{tile}}.tif -o {d}/st_{{tile}}.gpkg --res 10 --tap --tile-size 150 "
        "--value v --tolerance 0.5 --max-edge auto",
        "{d}/s.csv -o {d}/sc_{{tile}}.tif --res 10 --tap --tile-size 150 --concavity 20",
    ),
}


def kernels() -> dict:
    """Every :class:`~tinbuild._jit.Kernel` of the package, by ``module.name`` (every module
    imported; nothing compiled)."""
    import tinbuild
    from tinbuild._jit import Kernel

    found = {}
    for info in pkgutil.walk_packages(tinbuild.__path__, "tinbuild."):
        if info.name.rsplit(".", 1)[-1] in ("__main__", "_warm"):
            continue
        module = importlib.import_module(info.name)
        for name, value in vars(module).items():
            if isinstance(value, Kernel) and value.__module__ == info.name:
                found[f"{info.name}.{name}"] = value
    return found


def _calls(kernel, every: dict) -> set:
    """The kernels ``kernel`` names in its code (its globals that are kernels)."""
    code = kernel.py_func.__code__
    names = set(code.co_names)
    stack = [c for c in code.co_consts if hasattr(c, "co_names")]
    while stack:
        c = stack.pop()
        names.update(c.co_names)
        stack.extend(x for x in c.co_consts if hasattr(x, "co_names"))
    g = kernel.py_func.__globals__
    by_id = {id(k): name for name, k in every.items()}
    return {by_id[id(g[n])] for n in names if n in g and id(g[n]) in by_id}


def unshipped(compiled: set, every: dict) -> list:
    """The kernels not covered: neither compiled (``compiled``: names) nor inlined into a
    compiled kernel (directly or through other inlined kernels)."""
    inline = {n for n, k in every.items() if k.targetoptions.get("inline") == "always"}
    covered = set(compiled)
    frontier = list(compiled)
    while frontier:
        name = frontier.pop()
        for callee in _calls(every[name], every):
            if callee in inline and callee not in covered:
                covered.add(callee)
                frontier.append(callee)
    return sorted(set(every) - covered)


def api_runs(d: str) -> None:
    """What only the Python API reaches: the two half sweeps (``join_runs=False`` from 20,000
    points), the flips after the sweep, one thread, the GeoPackage blobs helper (and the
    breaklines' crossing check, rarely reached by a command)."""
    import numpy as np

    import tinbuild
    from tinbuild.io.write import gpkg

    xyz = np.loadtxt(os.path.join(d, "p.csv"), delimiter=",", skiprows=1)
    tinbuild.triangulate(xyz, join_runs=False, threads=2)
    tinbuild.triangulate(xyz, join_runs=False, threads=1)
    tin = tinbuild.triangulate(xyz[:5000], legalize="after")
    gpkg.geometry_blobs(tin.points, tin.triangles, polygon=True, has_z=True, srs_id=0)
    # the check that a partial arrangement of breaklines put no piece across the others
    # (reached only when at most half the segments cross)
    from tinbuild.breaklines import _may_cross

    _may_cross(xyz[:4, :2], np.array([[0, 1], [2, 3]]))


def _compiled(kernel) -> bool:
    if getattr(kernel, "_cfunc", None) is not None:  # an external kernel, bound
        return True
    return kernel._dispatcher is not None and bool(kernel.signatures)


def _signatures(kernel) -> list:
    sigs = [str(s) for s in kernel.signatures] if kernel._dispatcher is not None else []
    if getattr(kernel, "_cfunc", None) is not None:
        sigs.append(f"external {kernel.signature}")
    return sigs


def _say(message: str) -> None:
    print(f"tinbuild: {message}", flush=True)


def warm_part(into: str, part: str, data: str) -> dict:
    """Compile the kernels the runs of ``part`` reach into ``into`` (this process:
    ``TINBUILD_KERNELS`` must be ``numba`` before tinbuild is imported, as running the module
    sets it). Returns {kernel: signatures} of what this process compiled or loaded."""
    from tinbuild import _shipped
    from tinbuild.cli.main import main as command

    _shipped.ship_into(into)
    every = kernels()
    lines = PARTS[part]
    for i, line in enumerate(lines, 1):
        args = line.format(d=data).split() + ["--overwrite", "-q"]
        _say(f"compiling kernels ({part}, {i}/{len(lines)}): tinbuild {line.format(d='.')}")
        try:
            command(args)
        except SystemExit as e:
            if e.code:
                raise RuntimeError(f"warm-up run failed: tinbuild {' '.join(args)}") from e
    if part == "vectors":
        _say(f"compiling kernels ({part}): the Python API's own paths")
        api_runs(data)
    return {n: _signatures(k) for n, k in every.items() if _compiled(k)}


def _part(into: str, part: str, data: str) -> subprocess.Popen:
    env = dict(os.environ, TINBUILD_KERNELS="numba")
    args = [sys.executable, "-m", "tinbuild._warm", "--into", into, "--part", part, data]
    return subprocess.Popen(args, env=env)


def warm(into: str, jobs: int = 2) -> list:
    """Compile every kernel into ``into``: the engine's part first, then the others, ``jobs``
    at a time, each in its own process. Writes ``into/MANIFEST.json`` (what was compiled, what
    was not) and returns the kernels not compiled."""
    from tinbuild import _shipped

    t0 = time.perf_counter()
    c0 = _children_cpu()
    with tempfile.TemporaryDirectory(prefix="tinbuild-warm-") as data:
        from tinbuild.io.warm_inputs import write_inputs

        write_inputs(data)
        order = list(PARTS)
        if _part(into, order[0], data).wait() != 0:
            raise RuntimeError(f"warm-up part {order[0]} failed")
        rest = order[1:]
        while rest:
            running = [(p, _part(into, p, data)) for p in rest[:jobs]]
            rest = rest[jobs:]
            failed = [p for p, proc in running if proc.wait() != 0]
            if failed:
                raise RuntimeError(f"warm-up part {', '.join(failed)} failed")
    for folder, _, files in os.walk(into):  # the locks of the parts' saves (_shipped)
        for name in files:
            if name.endswith(".lock"):
                os.remove(os.path.join(folder, name))
    compiled: dict = {}
    for part in PARTS:
        with open(os.path.join(into, f"part-{part}.json")) as f:
            for name, sigs in json.load(f).items():
                have = compiled.setdefault(name, [])
                have.extend(s for s in sigs if s not in have)
        os.remove(os.path.join(into, f"part-{part}.json"))
    every = kernels()
    missing = unshipped(set(compiled), every)
    _say(
        f"compiled {len(compiled)} kernels ({sum(map(len, compiled.values()))} signatures) in "
        f"{time.perf_counter() - t0:.0f} s ({_children_cpu() - c0:.0f} s of CPU) into {into}"
    )
    manifest = {
        "kernels": dict(sorted(compiled.items())),
        "inlined": sorted(set(every) - set(compiled) - set(missing)),
        "unshipped": missing,
        "cpu": _shipped.cpu(),
        "versions": _shipped.versions(),
    }
    with open(os.path.join(into, "MANIFEST.json"), "w") as f:
        json.dump(manifest, f, indent=1, sort_keys=True)
    return missing


def _children_cpu() -> float:
    import resource

    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--into", required=True, help="the cache folder to fill")
    ap.add_argument("--jobs", type=int, default=2, help="parts compiled at once")
    ap.add_argument("--part", choices=list(PARTS), help=argparse.SUPPRESS)  # a worker's
    ap.add_argument("data", nargs="?", help=argparse.SUPPRESS)
    opts = ap.parse_args(argv)
    into = os.path.abspath(opts.into)
    os.makedirs(into, exist_ok=True)
    if opts.part:
        got = warm_part(into, opts.part, opts.data)
        with open(os.path.join(into, f"part-{opts.part}.json"), "w") as f:
            json.dump(got, f)
        return 0
    missing = warm(into, max(1, opts.jobs))
    if missing:
        _say("kernels no warm-up run compiles (add a run that reaches them to "
             "tinbuild._warm.PARTS): " + ", ".join(missing))  # fmt: skip
        return 1
    return 0


if __name__ == "__main__":
    os.environ["TINBUILD_KERNELS"] = "numba"
    if "tinbuild._jit" in sys.modules:  # pragma: no cover - imported before the variable
        raise SystemExit("tinbuild._warm must run as a script: python -m tinbuild._warm")
    sys.exit(main())
