"""Time read_points on a 1M-row x,y,z CSV written to a temporary folder.

Two files: survey-like precision (millimetres, e.g. 512345.678) and full ``repr`` precision
(17 significant digits, which take numpy's slow correctly rounded path). The first call also
compiles/loads the numba kernel, so it is timed separately.

    /work/venv/bin/python benchmarks/bench_read.py [--rows 1000000]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import numpy as np

from tinbuild.io.read.readers import read_points


def _write(path: str, xyz: np.ndarray, fmt: str) -> None:
    with open(path, "w") as fh:
        fh.write("x,y,z\n")
        if fmt == "repr":
            fh.write("\n".join(",".join(map(repr, row)) for row in xyz.tolist()))
        else:
            np.savetxt(fh, xyz, fmt=fmt, delimiter=",")
        fh.write("\n")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--rows", type=int, default=1_000_000)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    rng = np.random.default_rng(42)
    xyz = np.column_stack(
        [
            rng.uniform(400_000, 500_000, args.rows),
            rng.uniform(5_000_000, 5_100_000, args.rows),
            rng.uniform(0, 3_000, args.rows),
        ]
    )
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        read_points(
            [os.path.join(os.path.dirname(__file__), "..", "tests", "data", "MASS_topo.csv")]
        )
        warmup = time.perf_counter() - t
        print(f"| case | rows | MB | best of {args.repeat} (s) |")
        print("|---|---|---|---|")
        print(f"| first call (numba load/compile, 52 rows) | 52 | - | {warmup:.2f} |")
        for label, fmt in (("mm precision %.3f", "%.3f"), ("repr, 17 digits", "repr")):
            path = os.path.join(tmp, "points.csv")
            _write(path, xyz, fmt)
            size = os.path.getsize(path) / 1e6
            best = float("inf")
            for _ in range(args.repeat):
                t = time.perf_counter()
                pc = read_points([path], crs="EPSG:32632")
                best = min(best, time.perf_counter() - t)
            assert pc.xyz.shape == (args.rows, 3)
            if fmt == "repr":
                assert np.array_equal(pc.xyz, xyz)
            print(f"| {label} | {args.rows:,} | {size:.0f} | {best:.2f} |")


if __name__ == "__main__":
    main()
