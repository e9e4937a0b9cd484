"""Breakline (CDT) cases found by the adversarial fuzzing of the constrained engine, each
read from tests/data/found/breakline_*.csv (rows ``point,x,y,z`` then ``segment,i,j,kind``,
the values written with repr(), so bit-exact)."""

import csv
import subprocess
import sys
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from tinbuild import triangulate
from tinbuild.errors import DegenerateInputError

sys.path.insert(0, str(Path(__file__).parent))
from test_constrained import assert_segments_present  # noqa: E402

FOUND = Path(__file__).parent / "data" / "found"


def load(name):
    points, segments, kinds = [], [], []
    with open(FOUND / name, newline="") as f:
        for row in csv.DictReader(f):
            if row["type"] == "point":
                points.append([float(row["a"]), float(row["b"]), float(row["c"])])
            else:
                segments.append([int(row["a"]), int(row["b"])])
                kinds.append(row["c"])
    return np.array(points), np.array(segments), kinds


def _exact_crossing(p, q, r, s):
    """Exact intersection point of the lines pq and rs (rationals)."""
    p, q, r, s = ([Fraction(v) for v in pt[:2]] for pt in (p, q, r, s))
    d1 = (q[0] - p[0], q[1] - p[1])
    d2 = (s[0] - r[0], s[1] - r[1])
    den = d1[0] * d2[1] - d1[1] * d2[0]
    t = ((r[0] - p[0]) * d2[1] - (r[1] - p[1]) * d2[0]) / den
    return p[0] + t * d1[0], p[1] + t * d1[1]


def test_loop_limit_on_reversed_duplicate_segment():
    """Failed with InputError 'status 1' (LOOP_LIMIT) before 3d4ce71."""
    points, segments, kinds = load("breakline_loop_limit.csv")
    tin = triangulate(points, segments=segments, segment_kinds=kinds)
    tin.verify()
    assert_segments_present(tin, points, segments)


def test_no_hang_on_reversed_duplicate_segment():
    """Ran for over 100 s without reaching the step limit before 3d4ce71."""
    # In a subprocess: the kernel is numba code, so only killing the process stops it.
    code = (
        f"import sys; sys.path.insert(0, {str(Path(__file__).parent)!r})\n"
        "from test_constrained_found import load\n"
        "from test_constrained import assert_segments_present\n"
        "from tinbuild import triangulate\n"
        "p, s, k = load('breakline_hang.csv')\n"
        "tin = triangulate(p, segments=s, segment_kinds=k)\n"
        "tin.verify()\n"
        "assert_segments_present(tin, p, s)\n"
    )
    try:
        run = subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=60)
    except subprocess.TimeoutExpired:
        pytest.fail("triangulate did not return within 60 s")
    assert run.returncode == 0, run.stderr.decode()[-2000:]


def test_crossing_point_of_nearly_parallel_segments_is_on_both():
    """The crossing point was placed before the start of one segment (the line folded back,
    silently): orient2d_exact returned the top component of an uncompressed expansion, 41 %
    off. Now the point is the exact crossing to a few ulps -- and here, where the four points
    are collinear to within rounding (the TIN is two slivers a few ulps wide), that point lies
    outside the TIN whichever way it is rounded or pushed, so the result is the typed error
    that says so, never a wrong line -- or, since an end within rounding of both segments is
    taken for their crossing (the star of lines through one centre), the first segment goes
    through the end of the second that lies on it within rounding, and no point is added."""
    points, segments, kinds = load("breakline_crossing_off_segment.csv")
    try:
        tin = triangulate(points, segments=segments, segment_kinds=kinds)
    except DegenerateInputError as exc:
        assert "rounds outside it" in str(exc)
        return
    tin.verify()
    assert tin.stats.crossing_points == 1
    assert_segments_present(tin, points, segments)
    if tin.stats.crossings_on_points:
        assert not (tin.input_index < 0).any()
        # the end taken lies within 8 ulps + 2**-48 of the length of the other segment
        (a, b), (c, d) = points[segments[0], :2], points[segments[1], :2]
        for end, (p, q) in ((c, (a, b)), (d, (a, b)), (a, (c, d)), (b, (c, d))):
            pq = q - p
            fp, fq, fe = ([Fraction(v) for v in pt] for pt in (p, q, end))
            cross = (fq[0] - fp[0]) * (fe[1] - fp[1]) - (fq[1] - fp[1]) * (fe[0] - fp[0])
            dist = abs(float(cross)) / np.hypot(*pq)
            tol = 8 * np.spacing(np.abs([p, q]).max()) + np.hypot(*pq) * 2.0**-48
            if dist <= tol and 0 <= np.dot(end - p, pq) <= np.dot(pq, pq):
                break
        else:
            pytest.fail("no end lies within rounding of the other segment")
        return
    (k,) = np.flatnonzero(tin.input_index < 0)
    got = tin.points[k, :2]
    (a, b), (c, d) = points[segments[0]], points[segments[1]]
    ex, ey = _exact_crossing(a, b, c, d)
    tol = 8 * np.spacing(np.abs(points[:, :2]).max())
    assert abs(float(Fraction(got[0]) - ex)) <= tol
    assert abs(float(Fraction(got[1]) - ey)) <= tol
    assert_segments_present(tin, points, segments)


def test_crossing_within_rounding_of_a_hull_edge_is_pushed_inside():
    """Two segments P -> B and A -> Q, A and B just inside the hull edge P Q (1e-12..1e-17):
    their crossing lies within rounding of the hull, and the rounded point fell outside it
    (DegenerateInputError, 2 of 300 fuzz cases). It is now pushed inwards, square to the
    hull edge, by an ulp or so."""
    for seed in range(150):
        rng = np.random.default_rng(seed)
        s = rng.random() * 3
        d = 10.0 ** -rng.uniform(12, 17)
        t1, t2 = rng.uniform(0.05, 0.45), rng.uniform(0.55, 0.95)
        a = [t1, s * t1 + d * rng.random()]
        b = [t2, s * t2 + d * rng.random()]
        other = np.column_stack(
            [rng.random(20), rng.random(20) * 0.5 + 0.5 + s * rng.random(20) + 0.1]
        )
        xy = np.vstack([[0, 0], [1, s], a, b, other])
        seg = [[0, 3], [2, 1]]
        tin = triangulate(xy, segments=seg)
        tin.verify()
        assert_segments_present(tin, xy, seg)


def test_orient2d_exact_value_is_accurate_on_the_crossing_case():
    """orient2d_exact's value (not only its sign) is within 2**-50 of the exact one."""
    from tinbuild.kernels.predicates import orient2d_exact

    points, segments, _ = load("breakline_crossing_off_segment.csv")
    xy = points[:, :2]
    for (i, j), (k, m) in ((segments[0], segments[1]), (segments[1], segments[0])):
        for c in (k, m):
            a, b, p = xy[i], xy[j], xy[c]
            fa, fb, fp = ([Fraction(v) for v in q] for q in (a, b, p))
            exact = (fa[0] - fp[0]) * (fb[1] - fp[1]) - (fa[1] - fp[1]) * (fb[0] - fp[0])
            got = orient2d_exact(a[0], a[1], b[0], b[1], p[0], p[1])
            assert abs(Fraction(got) - exact) <= abs(exact) * Fraction(1, 2**50)
