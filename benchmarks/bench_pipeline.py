"""The pipeline redesign measured against the code before it: the same commands, interleaved.

Runs each command with the current sources and with those of a reference commit (checked out in
a temporary git worktree, run through PYTHONPATH) alternately, ``--repeat`` times each, after a
warm-up of each that fills its numba cache, and prints the best wall times and their ratio.

    /work/venv/bin/python benchmarks/bench_pipeline.py --ref d34de10 -n 300000 --repeat 5

Run it when the machine is quiet: it is a measurement, not a test.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MEUSE = os.path.join(REPO, "sample_data", "meuse.csv")


def command(src: str, args: list[str]) -> float:
    env = dict(os.environ, PYTHONPATH=src)
    code = "import sys; from tinbuild.cli.main import main; sys.exit(main())"
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", code, *args], env=env, capture_output=True,
                          text=True)  # fmt: skip
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{src}: {' '.join(args)} failed: {proc.stderr}")
    return wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ref", default="d34de10", help="the commit to compare with")
    ap.add_argument("-n", type=int, default=300_000, help="points of the large jobs")
    ap.add_argument("--repeat", type=int, default=5)
    opts = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-pipeline-") as tmp:
        ref = os.path.join(tmp, "ref")
        subprocess.run(["git", "-C", REPO, "worktree", "add", "-q", "--detach", ref, opts.ref],
                       check=True)  # fmt: skip
        try:
            rng = np.random.default_rng(1)
            x, y = rng.uniform(5e5, 5e5 + 1000, opts.n), rng.uniform(5.7e6, 5.7e6 + 1000, opts.n)
            pts = os.path.join(tmp, "pts.csv")
            np.savetxt(pts, np.column_stack([x, y, 100 + np.sin(x / 90) * np.cos(y / 70)]),
                       fmt="%.3f", delimiter=",", header="x,y,z", comments="")  # fmt: skip
            jobs = {
                "meuse.csv -> 40 m DEM": [MEUSE, "-o", "{out}.tif", "--res", "40"],
                f"{opts.n:,} points -> 1 m DEM": [pts, "-o", "{out}.tif", "--res", "1"],
                f"{opts.n:,} points -> TIN .gpkg": [pts, "-o", "{out}.gpkg"],
            }
            sources = {"new": os.path.join(REPO, "src"), "ref": os.path.join(ref, "src")}
            print(f"| job | before ({opts.ref}) s | after s | after / before |")
            print("|---|---|---|---|")
            for name, args in jobs.items():
                best = {}
                for k in range(opts.repeat + 1):  # the first round warms the caches
                    for label, src in sources.items():
                        out = os.path.join(tmp, f"{label}{k}")
                        wall = command(src, [a.format(out=out) for a in args] + ["--overwrite"])
                        if k:
                            best[label] = min(best.get(label, wall), wall)
                print(f"| {name} | {best['ref']:.2f} | {best['new']:.2f} | "
                      f"{best['new'] / best['ref']:.2f} |")  # fmt: skip
        finally:
            subprocess.run(["git", "-C", REPO, "worktree", "remove", "--force", ref], check=False)


if __name__ == "__main__":
    main()
