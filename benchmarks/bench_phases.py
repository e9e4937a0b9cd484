"""CPU seconds of the engine's phases, one thread, this tree against another, alternating.

    python benchmarks/bench_phases.py [--ref OTHER/src] [--n 1000000] [--rounds 3] [--repeat 5]

Each round runs one process per tree (this tree, then ``--ref``), one after the other; each
process makes the same uniform points (seed 1), warms the kernels up on 30,000 points, then
calls ``triangulate(threads=1)`` ``--repeat`` times with the strips (the default) and as the
single sweep (strips off), timing the kernels called from Python (``time.process_time`` around
each: the sweeps, the strips' place and join, the tie marks and breaks, the rest of the call)
and prints the best of each phase. CPU seconds of one thread, so less sensitive to a loaded
machine than wall time; compare trees within one run. Prints a markdown table.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# (module, kernel) pairs timed where tin.py calls them
TIMED = [
    ("sweep", "sweep_into"),
    ("strips", "strip_order"),
    ("strips", "turned"),
    ("strips", "place"),
    ("strips", "join"),
    ("ties", "mark_ties"),
    ("ties", "break_ties"),
    ("sweep", "hull_walk"),
]


def _worker(n: int, repeat: int) -> dict:
    import importlib

    import numpy as np

    import tinbuild.tin as tin

    rng = np.random.default_rng(1)
    pts = rng.random((n, 2))
    warm = rng.random((30_000, 2))
    for strips in (True, False):
        tin.STRIPS_MIN_POINTS = 20_000 if strips else 1 << 62
        tin.triangulate(warm, threads=1)
    spent: dict = {}

    def timed(name, fn):
        def call(*args):
            t = time.process_time()
            try:
                return fn(*args)
            finally:
                spent[name] = spent.get(name, 0.0) + time.process_time() - t

        return call

    for mod, name in TIMED:
        m = importlib.import_module(f"tinbuild.kernels.{mod}")
        if hasattr(m, name):  # (not every tree has every kernel)
            setattr(m, name, timed(name, getattr(m, name)))
    out = {}
    for label, strips in (("strips", True), ("single sweep", False)):
        tin.STRIPS_MIN_POINTS = 20_000 if strips else 1 << 62
        best: dict = {}
        for _ in range(repeat):
            spent.clear()
            t = time.process_time()
            res = tin.triangulate(pts, threads=1)
            spent["total"] = time.process_time() - t
            spent["other"] = spent["total"] - sum(
                v for k, v in spent.items() if k not in ("total", "other")
            )
            for k, v in spent.items():
                best[k] = min(best.get(k, 1e9), v)
        s = res.stats
        best["flips"] = s.flips
        best["flip_tests"] = s.flip_tests
        out[label] = best
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ref", help="the other tree's src")
    ap.add_argument("--n", type=int, default=1_000_000)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--worker", action="store_true")
    args = ap.parse_args()
    if args.worker:
        print(json.dumps(_worker(args.n, args.repeat)))
        return
    trees = [("this", str(ROOT / "src"))] + ([("ref", args.ref)] if args.ref else [])
    results: dict = {}
    for _ in range(args.rounds):
        for label, src in trees:
            env = dict(os.environ, PYTHONPATH=src, NUMBA_NUM_THREADS="1")
            cmd = [sys.executable, __file__, "--worker", "--n", str(args.n)]
            cmd += ["--repeat", str(args.repeat)]
            r = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
            for mode, phases in json.loads(r.stdout.strip().splitlines()[-1]).items():
                for k, v in phases.items():
                    cell = results.setdefault((mode, k), {})
                    cell[label] = min(cell.get(label, 1e9), v)
    load = os.getloadavg()[0]
    print(f"{args.n:,} points, one thread, best CPU s of {args.rounds} x {args.repeat}; ", end="")
    print(f"load average {load:.1f}\n")
    print("| mode | phase | " + " | ".join(t for t, _ in trees) + " |")
    print("|---|---|" + "---:|" * len(trees))
    for (mode, k), cell in results.items():
        fmt = "{:,.0f}" if k in ("flips", "flip_tests") else "{:.3f}"
        vals = " | ".join(fmt.format(cell[t]) if t in cell else "" for t, _ in trees)
        print(f"| {mode} | {k} | {vals} |")


if __name__ == "__main__":
    main()
