"""Benchmark of breaklines: the cost of inserting constraint segments, tinbuild vs Triangle.

N points in the unit square, of which the breakline vertices are a part: S segments on
non-crossing wavy "contour" polylines (sqrt(S) lines of sqrt(S) segments, across the whole
square). Each tool triangulates the points alone and the points with the segments, in the
same process, alternating, best of R repeats:

- tinbuild: ``triangulate(pts)`` vs ``triangulate(pts, segments=seg)``;
- Triangle (Shewchuk, python package ``triangle``): ``triangulate({'vertices'}, 'Q')`` vs
  ``triangulate({'vertices', 'segments'}, 'pcQ')`` (without ``c`` Triangle would remove the
  triangles outside the segments).

Prints a markdown table: seconds, the cost of the constraints as a fraction of the
unconstrained run (the difference of two best-of-R times: noisy), the constrain phase itself
(``Tin.stats.seconds_constrain``, median of the R runs) against the plain run, and tinbuild's
time as a ratio of Triangle's.

    python benchmarks/bench_constrain.py                  # 1M points, 10k and 100k segments
    python benchmarks/bench_constrain.py -n 200000 -s 1000 10000 -r 1
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import time

import numpy as np


def contour_lines(n_segments: int, rng):
    """sqrt(S) wavy polylines y = y_j + a sin(...) across x in [0, 1]; they never cross."""
    k = max(1, int(round(np.sqrt(n_segments))))
    per = max(1, n_segments // k)
    xs = np.linspace(0.0, 1.0, per + 1)
    pts = []
    seg = []
    at = 0
    for j in range(k):
        y0 = (j + 0.5) / k
        y = y0 + 0.3 / k * np.sin(2 * np.pi * (xs * 3 + rng.random()))
        pts.append(np.column_stack([xs, y]))
        seg.append(np.column_stack([np.arange(at, at + per), np.arange(at + 1, at + per + 1)]))
        at += per + 1
    return np.vstack(pts), np.vstack(seg)


def best(fn, repeats):
    times = []
    outs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        outs.append(fn())
        times.append(time.perf_counter() - t0)
    return min(times), outs


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-n", type=int, default=1_000_000, help="number of points in all")
    parser.add_argument("-s", type=int, nargs="+", default=[10_000, 100_000], help="segments")
    parser.add_argument("-r", type=int, default=3, help="repeats (best of)")
    args = parser.parse_args(argv)

    import triangle

    from tinbuild import triangulate

    rng = np.random.default_rng(2026)
    triangulate(rng.random((100, 2)), segments=[[0, 1]])  # compile / load the kernels
    print(f"# breaklines benchmark, {datetime.date.today()}, {platform.processor() or ''}")
    print(f"# {os.cpu_count()} cores, N = {args.n:,} points, best of {args.r}")
    print()
    print(
        "| segments | tinbuild plain s | tinbuild with segments s | constraint cost | "
        "constrain phase s (median) | phase / plain | "
        "Triangle plain s | Triangle 'pc' s | Triangle cost | tinbuild / Triangle (with) |"
    )
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for s in args.s:
        line_xy, seg = contour_lines(s, rng)
        pts = np.vstack([line_xy, rng.random((args.n - len(line_xy), 2))])
        t_plain, _ = best(lambda pts=pts: triangulate(pts), args.r)
        t_seg, tins = best(lambda pts=pts, seg=seg: triangulate(pts, segments=seg), args.r)
        tin = tins[-1]
        phase = float(np.median([t.stats.seconds_constrain for t in tins]))
        del tins
        tri_plain, _ = best(lambda pts=pts: triangle.triangulate({"vertices": pts}, "Q"), args.r)
        tri_seg, refs = best(
            lambda pts=pts, seg=seg: triangle.triangulate(
                {"vertices": pts, "segments": seg.astype(np.int32)}, "pcQ"
            ),
            args.r,
        )
        assert len(refs[-1]["triangles"]) == len(tin.triangles), "triangle counts differ"
        del refs
        print(
            f"| {len(seg):,} | {t_plain:.2f} | {t_seg:.2f} | {(t_seg - t_plain) / t_plain:.0%} | "
            f"{phase:.3f} | {phase / t_plain:.0%} | "
            f"{tri_plain:.2f} | {tri_seg:.2f} | {(tri_seg - tri_plain) / tri_plain:.0%} | "
            f"{t_seg / tri_seg:.2f}x |"
        )
        st = tin.stats
        print(
            f"<!-- {len(seg)} segments: constrain phase {st.seconds_constrain:.3f} s, "
            f"{st.constraint_crossed_flips} crossed-edge flips, {st.constraint_flips} "
            f"legalising flips, {st.constrained_edges} constrained edges -->"
        )


if __name__ == "__main__":
    main()
