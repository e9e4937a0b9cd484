"""The engine's layout: a Tin keeps its triangles and their neighbours (48 bytes a point); the
paper's edge tables are derived from them on first use, and a DEM run never derives them."""

from pathlib import Path

import numpy as np
import pytest

import tinbuild
from tinbuild import Job, run
from tinbuild.errors import VerificationError

DATA = Path(__file__).parent / "data"


def _held_bytes(tin) -> int:
    """Bytes of every array the Tin holds (a slice counts its whole buffer)."""
    seen = {}
    for value in vars(tin).values():
        if isinstance(value, np.ndarray):
            base = value.base if isinstance(value.base, np.ndarray) else value  # (numba's own)
            seen[id(base)] = base.nbytes
    return sum(seen.values())


@pytest.mark.parametrize("threads", [1, 2])
def test_a_tin_holds_about_80_bytes_a_point(threads):
    """points 24, triangles 24, neighbours 24, the two input maps 8 (2n triangle rows are
    allocated): no edge table, no triangle-edge table until asked for."""
    n = 60_000
    tin = tinbuild.triangulate(np.random.default_rng(7).random((n, 3)), threads=threads)
    assert tin.stats.strips > 1
    assert _held_bytes(tin) <= 80 * n + 65536
    ne = len(tin.edge_table)  # derived now: 72 bytes a point more
    assert ne == 3 * n - tin.stats.hull_vertices - 3 == tin.stats.edges
    assert _held_bytes(tin) >= 80 * n + 68 * n


CASES = {
    "uniform": lambda r: r.random((3000, 2)),
    "grid": lambda r: np.column_stack(
        [g.ravel() for g in np.meshgrid(np.arange(40.0), np.arange(30.0))]
    ),
    "rounded": lambda r: np.round(r.random((25_000, 2)) * 300) / 3,
}


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("legalize", ["incremental", "after"])
def test_derived_edge_tables_are_the_triangles_edges(case, legalize):
    xy = CASES[case](np.random.default_rng(11))
    tin = tinbuild.triangulate(xy, legalize=legalize)
    hull_first = tin.hull_table.copy()  # its edge ids found without the tables
    tv, nb = tin.triangles, tin.neighbors
    ed, te = tin.edge_table, tin.triangle_table
    sides = {(int(tv[t, k]), int(tv[t, (k + 1) % 3])) for t in range(len(tv)) for k in range(3)}
    edges = {tuple(sorted(s)) for s in sides}
    assert len(ed) == len(edges) == tin.stats.edges
    assert {tuple(sorted(r)) for r in ed[:, :2].tolist()} == edges
    for e, (s, w, left, right) in enumerate(ed.tolist()):
        k = list(te[left]).index(e)
        assert (tv[left, k], tv[left, (k + 1) % 3]) == (s, w)
        if right < 0:
            assert (w, s) not in sides  # a hull edge: no triangle runs it backwards
        else:
            j = list(te[right]).index(e)
            assert (tv[right, j], tv[right, (j + 1) % 3]) == (w, s)
    # the neighbours are what the tables say, and the hull's edge ids are the tables'
    own = np.arange(len(te))[:, None]
    np.testing.assert_array_equal(nb, np.where(ed[te, 2] == own, ed[te, 3], ed[te, 2]))
    np.testing.assert_array_equal(hull_first, tin.hull_table)
    fresh = tinbuild.triangulate(xy, legalize=legalize)
    fresh.edge_table  # noqa: B018 - the tables first, then the hull from them
    np.testing.assert_array_equal(fresh.hull_table, hull_first)
    assert np.all(ed[hull_first[:, 0], 3] == -1)
    assert np.all(hull_first[:, 2] == np.roll(hull_first[:, 1], -1))
    tin.verify()


def test_verify_names_neighbours_that_disagree():
    tin = tinbuild.triangulate(np.random.default_rng(2).random((500, 2)))
    t = int(np.argmax((tin.neighbors >= 0).all(axis=1)))
    tin.neighbors[t, 0] = tin.neighbors[t, 1]
    with pytest.raises(VerificationError, match="neighbours of triangle"):
        tin.verify()


def test_a_dem_run_never_derives_the_edge_tables(tmp_path):
    result = run(Job(inputs=[DATA / "autzen_trim.laz"], outputs=[tmp_path / "d.tif"], res=5.0))
    assert result.tin._edge_table is None and result.tin._triangle_table is None
    assert result.tin.stats.triangles > 100_000
    result.tin.verify()  # (derives them now)
    assert result.tin._edge_table is not None


def _quad_with_outer_triangles(rng, outer):
    """Triangles t0 = (A, B, P) and t1 = (B, A, D) on a random convex quadrilateral, the
    triangles across their sides B -> P and A -> D (t3, t2; ``outer``, else those sides are
    hull sides too), the other two sides on the hull; the outer triangles' third points far
    away (their edges stay legal)."""
    from tinbuild.kernels.predicates import orient2d

    while True:
        q = rng.random((4, 2))
        a, b, p, d = q
        if (
            orient2d(*a, *b, *p) > 0
            and orient2d(*b, *a, *d) > 0
            and orient2d(*p, *a, *d) > 0
            and orient2d(*d, *b, *p) > 0
        ):
            break
    xy = np.vstack((q, [[-1e6, 0.0], [1e6, 0.0]]))
    tv = np.array([[0, 1, 2], [1, 0, 3], [3, 0, 4], [2, 1, 5]], np.int32)
    nb = np.array([[1, 3, -1], [0, 2, -1], [1, -1, -1], [0, -1, -1]], np.int32)
    hull = np.array([3, 2, 0, 1, 2, 3], np.int32)  # (a triangle per hull side's start)
    if not outer:
        nb[:2, 1] = -1
        hull[:4] = [1, 0, 0, 1]
    return xy, tv, nb, hull


@pytest.mark.parametrize("outer", [True, False])
def test_legalize_around_flips_as_flip_does(outer):
    """legalize_around writes the flip out itself (a call of the compiled flip made the sweep
    1.2x slower than the previous engine's): the same tables and hull links as flips.flip."""
    from tinbuild.kernels.flips import flip, legalize_around
    from tinbuild.kernels.predicates import flip_s

    rng = np.random.default_rng(14)
    flipped = 0
    for _ in range(50):
        xy, tv, nb, hull = _quad_with_outer_triangles(rng, outer)
        tv2, nb2, hull2 = tv.copy(), nb.copy(), hull.copy()
        stack = np.array([4 * 0 + 0, 0, 0, 0], np.int32)  # side 0 of t0 (A -> B), opposite P
        counters = np.zeros(2, np.int64)
        legalize_around(xy, tv, nb, hull, 2, stack, 1, counters)
        if flip_s(*xy[0], *xy[1], *xy[2], *xy[3]) < 0:
            flip(tv2, nb2, hull2, np.zeros(0, np.uint8), 0, 0, 1, 0)
            flipped += 1
            assert counters.tolist() == [2 if outer else 1, 1]  # then A -> D if not on the hull
        else:
            assert counters.tolist() == [1, 0]
        assert tv.tolist() == tv2.tolist()
        assert nb.tolist() == nb2.tolist()
        assert hull.tolist() == hull2.tolist()
    assert 0 < flipped < 50
