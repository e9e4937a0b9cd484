"""breaklines.assemble: the lines' vertices and segments, whole arrays at a time (issue 25:
a road network of 5,000 two-vertex features spent 0.34 s in a loop over the lines), in the
lines' order, with the lines that leave the points' surface cut where they are."""

import numpy as np
import pytest

from tinbuild.breaklines import LineSet, assemble
from tinbuild.errors import InputError
from tinbuild.tin import triangulate


def _square_points(rng):
    corners = np.array([[0, 0], [10, 0], [10, 10], [0, 10]], float)
    xy = np.vstack([corners, rng.random((60, 2)) * 10])
    return np.column_stack([xy, xy[:, 0] + 2 * xy[:, 1]])  # z = x + 2 y: a plane


def _set(lines, has_z, kind="hard"):
    return LineSet(path="lines.gpkg", kind=kind, lines=[np.asarray(v, float) for v in lines],
                   has_z=np.asarray(has_z, bool))  # fmt: skip


def test_lines_keep_their_order_when_one_between_them_is_cut_at_the_surface(rng):
    pts = _square_points(rng)
    nan = np.nan
    inside = [[1, 1, nan], [4, 2, nan], [6, 6, nan]]
    crossing = [[5, 5, nan], [15, 5, nan]]  # leaves the square at x = 10: cut there
    with_z = [[2, 8, 100.0], [8, 8, 101.0]]
    far = [[20, 20, nan], [30, 30, nan]]  # wholly outside: dropped
    two = [[3, 3, nan], [3, 7, nan]]
    sets = [_set([inside, crossing, far], [False, False, False]),
            _set([with_z, two], [True, False], kind="soft")]  # fmt: skip
    asm = assemble(pts, sets, surface=lambda: triangulate(pts))
    n = len(pts)
    lines = asm.points[n:]
    # the vertices: inside (3), the cut piece (2), with_z (2), two (2); far is dropped
    assert asm.vertices == len(lines) == 9
    np.testing.assert_array_equal(lines[:3, :2], np.array(inside)[:, :2])
    assert lines[3, 0] == 5 and lines[4, 0] == pytest.approx(10) and lines[4, 0] <= 10
    np.testing.assert_array_equal(lines[5:7], np.array(with_z))
    np.testing.assert_array_equal(lines[7:, :2], np.array(two)[:, :2])
    # the surface z (the plane z = x + 2 y), the line's own z where it has one
    takes = np.r_[0:5, 7:9]
    np.testing.assert_allclose(lines[takes, 2], lines[takes, 0] + 2 * lines[takes, 1])
    # consecutive vertices of each piece, never across two pieces
    expected = [(0, 1), (1, 2), (3, 4), (5, 6), (7, 8)]
    assert [tuple(s) for s in asm.segments - n] == expected
    assert list(asm.kinds) == ["hard", "hard", "hard", "soft", "soft"]
    assert (asm.lines_in, asm.lines_cut, asm.lines_dropped) == (5, 1, 1)
    assert asm.warnings == ["breaklines without z have no surface beyond the points' TIN: 1 "
                            "line(s) cut at its edge, 1 outside it dropped"]  # fmt: skip


def test_a_file_of_lines_all_far_from_the_points_is_still_refused(rng):
    pts = _square_points(rng)
    far = _set([[[20, 20, 1.0], [30, 30, 2.0]], [[40, 40, 1.0], [50, 41, 1.0]]], [True, True])
    with pytest.raises(InputError, match="every line lies outside the points' extent"):
        assemble(pts, [far])
    # one line of the file crossing the points' box (no vertex in it) makes the file near
    crossing = _set([[[20, 20, 1.0], [30, 30, 2.0]], [[-5, 5, 1.0], [15, 5, 1.0]]], [True, True])
    asm = assemble(pts, [crossing])
    assert asm.vertices == 4 and len(asm.segments) == 2
