"""The first runs in a fresh environment: what compiling the kernels costs, job by job and kernel
by kernel.

    /work/venv/bin/python benchmarks/bench_compile.py [--points 20000] [--res 2] [--json FILE]

In a private empty NUMBA_CACHE_DIR (a temporary folder it makes; nothing else is cached there),
three commands run one after the other, each in its own process, with the sources of this
checkout (PYTHONPATH=src): (1) a CSV of ``--points`` random points -> TIN GeoPackage, (2) then a
DEM of the same CSV (``--res`` m; its DEM kernels compile), (3) then a LAS file of the same
points -> DEM (what reading LAS adds). Then the three again, warm. Prints the wall and CPU
seconds of each process (CPU: user + system; steadier on a loaded machine), and a table of the
kernels compiled: each kernel's own compile CPU seconds (numba's ``numba:compile`` events, the
time of the kernels it compiled on the way left out), the run that compiled it, and its
specialisations (signatures). Kernels inlined (``jit_inline``) have no row: their typing is
part of their callers'. Sorted by cost; a row per module follows.

``--json FILE`` also writes the figures, for comparing two trees (``--src`` runs another
checkout's ``src``).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

#: Runs the command-line tool with a numba event listener that times every compile of a
#: tinbuild kernel (thread CPU seconds, nested compiles subtracted from their caller), then
#: writes {kernel: [own CPU s, inclusive CPU s, compiles, signatures]} to argv[1].
_CHILD = """
import json, sys, threading, time
from numba.core import event

out = sys.argv[1]
local = threading.local()
rows = {}

def name_of(ev):
    d = ev.data.get("dispatcher") if isinstance(ev.data, dict) else None
    f = getattr(d, "py_func", None)
    return (f.__module__ + "." + f.__qualname__) if f is not None else "?", d

phases = {}

class Timer(event.Listener):
    # one stack of frames (compiles, compiler passes, LLVM work) per thread: a kernel's own
    # time leaves out the kernels compiled inside it, a phase's own time every nested frame
    def __init__(self, kind):
        self.kind = kind
    def on_start(self, ev):
        stack = getattr(local, "stack", None)
        if stack is None:
            stack = local.stack = []
        stack.append([time.thread_time(), 0.0, 0.0])
    def on_end(self, ev):
        t0, children, compiles = local.stack.pop()
        spent = time.thread_time() - t0
        if local.stack:
            local.stack[-1][1] += spent
            local.stack[-1][2] += spent if self.kind == "compile" else compiles
        if self.kind == "compile":
            name, d = name_of(ev)
            row = rows.setdefault(name, [0.0, 0.0, 0, 0, d])
            row[0] += spent - compiles
            row[1] += spent
            row[2] += 1
            phase = "dispatcher (outside passes)"
        elif self.kind == "run_pass":
            phase = ev.data.get("name", "?").split(" [")[0]
        else:
            phase = "LLVM (llvm_lock, outside passes)"
        phases[phase] = phases.get(phase, 0.0) + spent - children

for kind in ("compile", "run_pass", "llvm_lock"):
    event.register("numba:" + kind, Timer(kind))
from tinbuild.cli.main import main
try:
    main(sys.argv[2:])
except SystemExit as e:
    if e.code:
        raise
result = {}
for name, (own, inclusive, n, _, d) in rows.items():
    if name.startswith("tinbuild."):
        sigs = [str(s) for s in d.signatures]
        result[name] = [own, inclusive, n, len(sigs), sigs if len(sigs) > 1 else []]
with open(out, "w") as f:
    json.dump({"kernels": result, "phases": phases}, f)
"""


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def run(src: str, cache: str, args: list[str], table: str) -> tuple[float, float, dict]:
    env = dict(os.environ, PYTHONPATH=src, NUMBA_CACHE_DIR=cache)
    for name in ("NUMBA_DEBUG_CACHE", "PYTHONDONTWRITEBYTECODE", "TINBUILD_KERNELS"):
        env.pop(name, None)
    t0, c0 = time.perf_counter(), _children_cpu()
    proc = subprocess.run([sys.executable, "-c", _CHILD, table, *args, "-q"], env=env,
                          capture_output=True, text=True)  # fmt: skip
    wall, cpu = time.perf_counter() - t0, _children_cpu() - c0
    if proc.returncode != 0:
        raise SystemExit(f"tinbuild {' '.join(args)} failed:\n{proc.stderr}")
    with open(table) as f:
        return wall, cpu, json.load(f)


def make_inputs(tmp: str, n: int) -> tuple[str, str]:
    import laspy

    rng = np.random.default_rng(11)
    x, y = rng.uniform(0, 2000, n), rng.uniform(0, 2000, n)
    z = 10 + np.sin(x / 90) * np.cos(y / 70)
    csv = os.path.join(tmp, "p.csv")
    np.savetxt(csv, np.column_stack([x, y, z]), fmt="%.3f", delimiter=",", header="x,y,z",
               comments="")  # fmt: skip
    header = laspy.LasHeader(point_format=3, version="1.2")
    header.scales, header.offsets = [0.001] * 3, [0.0, 0.0, 0.0]
    las = laspy.LasData(header)
    las.x, las.y, las.z = x, y, z
    las.classification = np.full(n, 2, np.uint8)
    path = os.path.join(tmp, "p.las")
    las.write(path)
    return csv, path


def measure(src: str, points: int, res: float) -> dict:
    with tempfile.TemporaryDirectory(prefix="bench-compile-") as tmp:
        csv, las = make_inputs(tmp, points)
        cache = os.path.join(tmp, "numba-cache")
        os.mkdir(cache)
        jobs = [
            (f"{points:,}-point CSV -> TIN .gpkg", [csv, "-o", os.path.join(tmp, "t.gpkg")]),
            (f"then its {res:g} m DEM .tif", [csv, "-o", os.path.join(tmp, "d.tif"), "--res",
                                              str(res)]),  # fmt: skip
            (f"then the same points as LAS -> {res:g} m DEM",
             [las, "-o", os.path.join(tmp, "l.tif"), "--res", str(res)]),
        ]  # fmt: skip
        result = {"jobs": [], "kernels": {}, "phases": {}}
        for i, (name, args) in enumerate(jobs):
            wall, cpu, got = run(src, cache, args, os.path.join(tmp, f"k{i}.json"))
            kernels = got["kernels"]
            result["jobs"].append({"job": name, "cold": [wall, cpu], "compiled": len(kernels)})
            for k, row in kernels.items():
                result["kernels"].setdefault(k, row + [i + 1])
            for k, seconds in got["phases"].items():
                result["phases"][k] = result["phases"].get(k, 0.0) + seconds
        for i, (_, args) in enumerate(jobs):
            out = args[2]
            args = [*args[:2], out.replace(".", "_warm."), *args[3:]]
            wall, cpu, _ = run(src, cache, args, os.path.join(tmp, f"w{i}.json"))
            result["jobs"][i]["warm"] = [wall, cpu]
        return result


def report(result: dict, top: int) -> None:
    print("| job (own process, empty cache at the start) | cold s (CPU s) | warm s (CPU s) | "
          "kernels compiled |")  # fmt: skip
    print("|---|---:|---:|---:|")
    for job in result["jobs"]:
        (cw, cc), (ww, wc) = job["cold"], job["warm"]
        print(f"| {job['job']} | {cw:.1f} ({cc:.1f}) | {ww:.1f} ({wc:.1f}) | {job['compiled']} |")
    rows = sorted(result["kernels"].items(), key=lambda kv: -kv[1][0])
    total = sum(r[0] for _, r in rows)
    print()
    print(f"| kernel (own compile CPU s; total {total:.1f}) | CPU s | incl. callees | "
          "specialisations | job |")  # fmt: skip
    print("|---|---:|---:|---:|---:|")
    for name, (own, inclusive, _, sigs, _, job) in rows[:top]:
        print(
            f"| {name.removeprefix('tinbuild.')} | {own:.2f} | {inclusive:.2f} | {sigs} | {job} |"
        )
    rest = rows[top:]
    if rest:
        print(f"| {len(rest)} more | {sum(r[0] for _, r in rest):.2f} | | "
              f"{sum(r[3] for _, r in rest)} | |")  # fmt: skip
    modules: dict = {}
    for name, (own, _, _, sigs, _, _) in rows:
        m = modules.setdefault(name.rsplit(".", 1)[0], [0.0, 0, 0])
        m[0], m[1], m[2] = m[0] + own, m[1] + 1, m[2] + sigs
    print()
    print("| module | compile CPU s | kernels | specialisations |")
    print("|---|---:|---:|---:|")
    for name, (own, n, sigs) in sorted(modules.items(), key=lambda kv: -kv[1][0]):
        print(f"| {name.removeprefix('tinbuild.')} | {own:.2f} | {n} | {sigs} |")
    print()
    print("| phase of numba's compiles (all jobs) | own CPU s |")
    print("|---|---:|")
    for name, seconds in sorted(result["phases"].items(), key=lambda kv: -kv[1])[:12]:
        print(f"| {name} | {seconds:.2f} |")
    twice = [(name, r[4]) for name, r in rows if r[4]]
    if twice:
        print()
        print("Kernels compiled for more than one signature:")
        for name, sigs in twice:
            print(f"- {name.removeprefix('tinbuild.')}: " + "; ".join(sigs))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=20_000)
    ap.add_argument("--res", type=float, default=2.0, help="DEM cell size (the square is 2 km)")
    ap.add_argument("--src", default=os.path.join(REPO, "src"), help="the tinbuild sources")
    ap.add_argument("--top", type=int, default=40, help="kernel rows before the rest")
    ap.add_argument("--json", help="also write the figures to this file")
    opts = ap.parse_args()
    result = measure(os.path.abspath(opts.src), opts.points, opts.res)
    if opts.json:
        with open(opts.json, "w") as f:
            json.dump(result, f, indent=1)
    report(result, opts.top)


if __name__ == "__main__":
    main()
