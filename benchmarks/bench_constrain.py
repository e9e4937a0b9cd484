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

Then dense nets of crossing lines (issue 25), each against Triangle's whole CDT of the same
input ('pcQ': Triangle splits crossing segments as tinbuild does; both add the same points):

- ``grid600``: 600 lines in a grid (300 along x, 300 along y, one segment each, jittered:
  90,000 crossings) over 2,000 random points;
- ``grid600_on_grid100``: the same lines over a 10 x 10 grid of 100 points;
- ``roads``: 300 wavy polylines of 25 vertices at random angles across the square (a road
  network: crossings at every angle, about 30,000) over 2,000 points;
- ``parcels``: a 120 x 120 grid of lines turned by 17 degrees (parcel boundaries, 14,400
  crossings, none along an axis) over 2,000 points.

For each: the seconds of tinbuild's whole call and of its constrain phase, Triangle's whole
call (wall, best of R, alternating), and the ratios; the points and crossings added must match.

    python benchmarks/bench_constrain.py                  # 1M points, 10k and 100k segments
    python benchmarks/bench_constrain.py -n 200000 -s 1000 10000 -r 1
    python benchmarks/bench_constrain.py --crossing-only -r 5
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import time
import warnings

import numpy as np

from _results import Recorder, add_json_argument  # benchmarks/_results.py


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


def grid_net(k: int, rng, angle_deg: float = 0.0):
    """k lines along x and k along y across the unit square (jittered; turned by
    ``angle_deg`` about the centre, clipped to the square's inside): (points, segments)."""
    t = (np.arange(k) + 0.5) / k + rng.uniform(-0.2, 0.2, k) / k
    u = (np.arange(k) + 0.5) / k + rng.uniform(-0.2, 0.2, k) / k
    ends = [((0.001, y), (0.999, y)) for y in t] + [((x, 0.001), (x, 0.999)) for x in u]
    ends = np.array(ends, float)
    if angle_deg:
        c, s = np.cos(np.radians(angle_deg)), np.sin(np.radians(angle_deg))
        centred = (ends - 0.5) * 1.45  # longer, then turned, then cut to the square
        turned = centred @ np.array([[c, s], [-s, c]]) + 0.5
        ends = np.array([_clip_to_square(p, q) for p, q in turned])
        ends = ends[~np.isnan(ends).any(axis=(1, 2))]
    pts = ends.reshape(-1, 2)
    return pts, np.arange(len(pts)).reshape(-1, 2)


def _clip_to_square(p, q, lo=0.001, hi=0.999):
    """Segment p q cut to the square [lo, hi]^2 (Liang-Barsky), or NaNs."""
    d = q - p
    t0, t1 = 0.0, 1.0
    for k in range(2):
        for bound, sign in ((lo, -1.0), (hi, 1.0)):
            den = sign * d[k]
            num = sign * (bound - p[k])
            if den == 0:
                if num < 0:
                    return np.full((2, 2), np.nan)
                continue
            t = num / den
            if den > 0:
                t1 = min(t1, t)
            else:
                t0 = max(t0, t)
    if t0 >= t1:
        return np.full((2, 2), np.nan)
    return np.array([p + t0 * d, p + t1 * d])


def roads(count: int, per: int, rng):
    """``count`` wavy polylines of ``per`` vertices across the square at random angles."""
    pts, seg, at = [], [], 0
    for _ in range(count):
        a = rng.uniform(0, np.pi)
        c = rng.uniform(0.2, 0.8, 2)
        s = np.linspace(-0.7, 0.7, per)
        line = c + np.outer(s, [np.cos(a), np.sin(a)])
        line += np.outer(np.sin(s * rng.uniform(3, 9)), [-np.sin(a), np.cos(a)]) * 0.03
        line = line[np.all((line > 0.001) & (line < 0.999), axis=1)]
        if len(line) < 2:
            continue
        pts.append(line)
        seg.append(np.column_stack([np.arange(at, at + len(line) - 1),
                                    np.arange(at + 1, at + len(line))]))  # fmt: skip
        at += len(line)
    return np.vstack(pts), np.vstack(seg)


def crossing_cases(rng):
    """(name, points, segments) of the crossing nets (see the module)."""
    cases = []
    lxy, seg = grid_net(300, rng)
    cases.append(("grid600", np.vstack([lxy, rng.random((2000, 2))]), seg))
    g = (np.arange(10) + 0.5) / 10
    grid100 = np.array([(x, y) for x in g for y in g])
    cases.append(("grid600_on_grid100", np.vstack([lxy, grid100]), seg))
    rxy, rseg = roads(300, 25, rng)
    cases.append(("roads", np.vstack([rxy, rng.random((2000, 2))]), rseg))
    pxy, pseg = grid_net(120, rng, angle_deg=17.0)
    cases.append(("parcels", np.vstack([pxy, rng.random((2000, 2))]), pseg))
    return cases


def crossing_table(repeats: int, recorder=None) -> None:
    import triangle

    from tinbuild import triangulate

    rng = np.random.default_rng(2025)
    print()
    print("| case | points | segments | crossings | tinbuild s | constrain phase s | "
          "Triangle 'pcQ' s | tinbuild / Triangle | constrain phase / Triangle |")  # fmt: skip
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name, pts, seg in crossing_cases(rng):
        triangulate(pts, segments=seg)  # (the kernels' compile or load)
        ours, theirs, phases = [], [], []
        tin = ref = None
        for _ in range(repeats):
            t0 = time.perf_counter()
            tin = triangulate(pts, segments=seg)
            ours.append(time.perf_counter() - t0)
            phases.append(tin.stats.seconds_constrain)
            t0 = time.perf_counter()
            ref = triangle.triangulate({"vertices": pts, "segments": seg.astype(np.int32)}, "pcQ")
            theirs.append(time.perf_counter() - t0)
        added = len(tin.points) - len(pts)
        assert added == len(ref["vertices"]) - len(pts), (name, added, len(ref["vertices"]))
        assert len(tin.triangles) == len(ref["triangles"]), name
        a, p, b = min(ours), min(phases), min(theirs)
        row = f"| {name} | {len(pts):,} | {len(seg):,} | {tin.stats.crossing_points:,} | "
        row += f"{a:.3f} | {p:.3f} | {b:.3f} | {a / b:.2f}x | {p / b:.2f}x |"
        print(row, flush=True)
        if recorder is not None:
            case = f"{name}: {len(pts):,} points, {len(seg):,} lines"
            recorder.add("crossing lines", case, "tinbuild", a, ref="triangle",
                         constrain_s=p, crossings=int(tin.stats.crossing_points))  # fmt: skip
            recorder.add("crossing lines", case, "triangle", b, ref="triangle")


def pipeline_table(repeats: int, recorder=None) -> None:
    """The same nets through the pipeline, as a command runs them: the lines read from a
    GeoPackage (one feature a segment, no z: they take the points' surface), assembled,
    crossed among themselves (``breaklines.arrangement``: the crossing points the same in
    every tile of a batch), then the constrained TIN of the points with them. Timed per
    step with ``run(after_step=...)``: ``constrain`` (reading the lines) and ``triangulate``
    (all the rest, what Triangle's call does), Triangle's whole CDT beside them."""
    import tempfile

    import pyogrio
    import shapely
    import triangle

    import tinbuild

    rng = np.random.default_rng(2025)
    print()
    print("| case | lines read s | TIN step s | Triangle 'pcQ' s | TIN step / Triangle | "
          "with the reading / Triangle |")  # fmt: skip
    print("|---|---:|---:|---:|---:|---:|")
    with tempfile.TemporaryDirectory(prefix="bench_constrain_") as folder:
        for name, pts, seg in crossing_cases(rng):
            xy = pts * 1000.0
            lines = shapely.linestrings(np.stack([xy[seg[:, 0]], xy[seg[:, 1]]], axis=1))
            path = os.path.join(folder, f"{name}.gpkg")
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # "'crs' was not provided"
                pyogrio.raw.write(path, geometry=shapely.to_wkb(lines), field_data=[],
                                  fields=[], geometry_type="LineString", driver="GPKG")  # fmt: skip
            job = tinbuild.Job(points=np.column_stack([xy, np.zeros(len(xy))]),
                               outputs=[os.path.join(folder, f"{name}.tif")], res=50.0,
                               breaklines=[path], overwrite=True)  # fmt: skip
            reads, tins, theirs = [], [], []
            marks = {}
            for k in range(repeats + 1):
                marks.clear()
                tinbuild.run(
                    job, after_step=lambda n, _s, m=marks: m.__setitem__(n, time.perf_counter())
                )
                t0 = time.perf_counter()
                triangle.triangulate({"vertices": xy, "segments": seg.astype(np.int32)}, "pcQ")
                if k:  # (the first: the kernels' load)
                    theirs.append(time.perf_counter() - t0)
                    reads.append(marks["constrain"] - marks["clean"])
                    tins.append(marks["triangulate"] - marks["constrain"])
            r, t, b = min(reads), min(tins), min(theirs)
            print(f"| {name} | {r:.3f} | {t:.3f} | {b:.3f} | {t / b:.2f}x | {(r + t) / b:.2f}x |",
                  flush=True)  # fmt: skip
            if recorder is not None:
                case = f"{name}: {len(pts):,} points, {len(seg):,} lines (pipeline)"
                recorder.add("crossing lines, pipeline", case, "tinbuild", t, ref="triangle",
                             read_s=r)  # fmt: skip
                recorder.add("crossing lines, pipeline", case, "triangle", b, ref="triangle")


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
    parser.add_argument("--crossing-only", action="store_true",
                        help="only the nets of crossing lines")  # fmt: skip
    add_json_argument(parser)
    args = parser.parse_args(argv)
    recorder = Recorder("constrain")
    if args.crossing_only:
        print(f"# crossing breaklines, {datetime.date.today()}, {os.cpu_count()} cores, best of "
              f"{args.r}")  # fmt: skip
        crossing_table(args.r, recorder)
        pipeline_table(args.r, recorder)
        if args.json is not None:
            recorder.save(args.json or None, note=f"Best of {args.r}, alternating.")
        return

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
        case = f"{args.n:,} points, {len(seg):,} contour segments"
        recorder.add("contour lines", case, "tinbuild", t_seg, ref="triangle",
                     plain_s=t_plain, constrain_s=phase)  # fmt: skip
        recorder.add("contour lines", case, "triangle", tri_seg, ref="triangle", plain_s=tri_plain)
        st = tin.stats
        print(
            f"<!-- {len(seg)} segments: constrain phase {st.seconds_constrain:.3f} s, "
            f"{st.constraint_crossed_flips} crossed-edge flips, {st.constraint_flips} "
            f"legalising flips, {st.constrained_edges} constrained edges -->"
        )
    crossing_table(args.r, recorder)
    pipeline_table(args.r, recorder)
    if args.json is not None:
        recorder.save(args.json or None, note=f"Best of {args.r}.")


if __name__ == "__main__":
    main()
