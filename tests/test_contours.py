"""Contours traced on the TIN: planes, cones, vertices exactly at a level, trimmed TINs, run(Job)
and the command's usage errors.

The checker :func:`check_contours` is independent of the tracing kernel: it recomputes each
triangle's piece by brute force and compares the lines with them.
"""

import math
import os
import shutil
import warnings
from collections import Counter

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import tinbuild
from tinbuild import Job, run
from tinbuild.contours import MAX_LEVELS, contour_levels, contour_lines
from tinbuild.errors import InputError, OutputError

# --- the independent checker -----------------------------------------------------------------


def kept_neighbors(tin, keep):
    nb = np.asarray(tin.neighbors).copy()
    if keep is not None:
        valid = nb >= 0
        gone = np.zeros(nb.shape, dtype=bool)
        gone[valid] = ~keep[nb[valid]]
        nb[gone] = -1
    return nb


def raw_pieces(tin, level, keep=None):
    """Every kept triangle's directed piece at ``level`` as (node_in, node_out), brute force.

    Above: z >= level. The piece runs from the side going above -> below (CCW) to the side going
    below -> above, so that the higher ground is on its left. A node is a vertex id when the
    crossing is the vertex itself (z == level), else n + edge id.
    """
    n = len(tin.points)
    z = tin.points[:, 2]
    pieces = []
    for t, tri in enumerate(tin.triangles):
        if keep is not None and not keep[t]:
            continue
        above = [z[v] >= level for v in tri]
        if all(above) or not any(above):
            continue
        nodes = {}
        for k in range(3):
            a, b = int(tri[k]), int(tri[(k + 1) % 3])
            if above[k] == above[(k + 1) % 3]:
                continue
            w = a if z[a] >= level else b
            node = w if z[w] == level else n + int(tin.triangle_table[t, k])
            nodes["in" if above[k] else "out"] = node
        pieces.append((t, nodes["in"], nodes["out"]))
    return pieces


def node_triangles(tin, keep):
    """For each node key, the set of kept triangles it touches."""
    n = len(tin.points)
    touch = {}
    for t, tri in enumerate(tin.triangles):
        if keep is not None and not keep[t]:
            continue
        for k in range(3):
            touch.setdefault(int(tri[k]), set()).add(t)
            touch.setdefault(n + int(tin.triangle_table[t, k]), set()).add(t)
    return touch


def boundary_nodes(tin, keep):
    """Node keys on the boundary of the kept TIN (edges with one kept side, their vertices)."""
    n = len(tin.points)
    nb = kept_neighbors(tin, keep)
    out = set()
    for t, tri in enumerate(tin.triangles):
        if keep is not None and not keep[t]:
            continue
        for k in range(3):
            if nb[t, k] < 0:
                out.add(n + int(tin.triangle_table[t, k]))
                out.add(int(tri[k]))
                out.add(int(tri[(k + 1) % 3]))
    return out


def check_contours(tin, c, keep=None, tol=1e-9):
    """Every invariant of a Contours result against brute force; returns per-level pieces."""
    n = len(tin.points)
    pts = tin.points
    z = pts[:, 2]
    edges = tin.edge_table
    scale = max(1.0, float(np.abs(pts[:, :2]).max()))
    zscale = max(1.0, float(np.abs(z).max()))
    touch = node_triangles(tin, keep)
    boundary = boundary_nodes(tin, keep)
    assert np.all(np.diff(c.starts) >= 2)
    assert len(c.elev) == len(c.closed) == len(c.starts) - 1
    assert set(np.unique(c.elev)) <= set(c.levels)
    by_level = {}
    for i in range(len(c)):
        a, b = c.starts[i], c.starts[i + 1]
        xy, nodes, level = c.xy[a:b], c.nodes[a:b], c.elev[i]
        # every vertex on a TIN edge (or a TIN vertex exactly at the level), z interpolates
        for p, node in zip(xy, nodes, strict=True):
            if node < n:
                assert z[node] == level
                assert np.array_equal(p, pts[node, :2])
            else:
                u, w = edges[node - n, :2]
                zu, zw = z[u], z[w]
                assert min(zu, zw) < level <= max(zu, zw)
                d = pts[w, :2] - pts[u, :2]
                s = float(np.dot(p - pts[u, :2], d) / np.dot(d, d))
                assert -tol <= s <= 1 + tol
                assert np.allclose(p, pts[u, :2] + s * d, atol=tol * scale, rtol=0)
                # s carries the rounding of coordinates of size `scale` over an edge of length |d|
                slack = abs(zw - zu) * 8 * np.finfo(float).eps * scale / math.sqrt(np.dot(d, d))
                assert abs(zu + s * (zw - zu) - level) <= tol * zscale + slack
        # no zero-length piece; consecutive vertices share a kept triangle
        assert np.all(np.any(xy[1:] != xy[:-1], axis=1)), "zero-length piece"
        for p, q in zip(nodes[:-1], nodes[1:], strict=True):
            assert touch.get(int(p), set()) & touch.get(int(q), set()), "a piece outside a triangle"
        if c.closed[i]:
            assert np.array_equal(xy[0], xy[-1]) and nodes[0] == nodes[-1]
            assert len(xy) >= 4
        else:
            assert int(nodes[0]) in boundary and int(nodes[-1]) in boundary, "open line inside"
            assert not np.array_equal(xy[0], xy[-1]) or nodes[0] != nodes[-1]
        by_level.setdefault(level, []).extend(
            zip(nodes[:-1].tolist(), nodes[1:].tolist(), strict=True)
        )
    for level in c.levels:
        raw = [(p, q) for _, p, q in raw_pieces(tin, level, keep) if p != q]
        raw_set = Counter(raw)
        # a piece along an edge at the level with lower ground on both sides cancels its twin
        expected = Counter({pq: k for pq, k in raw_set.items() if (pq[1], pq[0]) not in raw_set})
        got = Counter(by_level.get(level, []))
        assert got == expected, f"level {level}: pieces differ from brute force"
        assert max(got.values(), default=1) == 1, "a piece used twice"
        undirected = Counter(frozenset(pq) for pq in got)
        assert max(undirected.values(), default=1) == 1, "a segment drawn twice"
    return by_level


def plane_tin(rng, n=300, a=0.37, b=-1.21, c=4.0):
    xy = rng.uniform(0, 100, (n, 2))
    return tinbuild.triangulate(np.c_[xy, a * xy[:, 0] + b * xy[:, 1] + c]), (a, b, c)


# --- planes ------------------------------------------------------------------------------------


def test_plane_contours_are_straight_lines_at_the_right_place(rng):
    tin, (a, b, c) = plane_tin(rng)
    lines = contour_lines(tin, 7.3, base=0.5)
    check_contours(tin, lines)
    z = tin.points[:, 2]
    inside = lines.levels[(lines.levels > z.min()) & (lines.levels < z.max())]
    assert len(inside) >= 10
    # one open line per level crossing the hull
    assert sorted(lines.elev.tolist()) == sorted(inside.tolist())
    assert not lines.closed.any()
    grad = np.array([a, b]) / math.hypot(a, b)
    for i in range(len(lines)):
        xyz = lines.coords(i)
        level = lines.elev[i]
        assert np.all(xyz[:, 2] == level)
        assert np.isclose(level, 0.5 + 7.3 * round((level - 0.5) / 7.3), rtol=0, atol=1e-12)
        # on the plane's line a x + b y + c = level
        resid = a * xyz[:, 0] + b * xyz[:, 1] + c - level
        assert np.abs(resid).max() <= 1e-9 * 100
        # collinear: distance to the chord, relative to its length
        p0, p1 = xyz[0, :2], xyz[-1, :2]
        chord = p1 - p0
        length = np.hypot(*chord)
        rel = xyz[:, :2] - p0
        dist = np.abs(chord[0] * rel[:, 1] - chord[1] * rel[:, 0]) / length
        assert dist.max() <= 1e-9 * length
        # the higher ground is on the left of the line's direction
        assert (chord[0] * grad[1] - chord[1] * grad[0]) / length > 0.999
        # the line spans the hull: its ends are on the hull
        assert len(xyz) >= 2


def test_plane_levels_follow_base_and_interval(rng):
    tin, _ = plane_tin(rng, n=50)
    z = tin.points[:, 2]
    levels = contour_lines(tin, 2.5, base=-0.25).levels
    assert levels[0] >= z.min() and levels[-1] <= z.max()
    assert levels[0] - 2.5 < z.min() and levels[-1] + 2.5 > z.max()
    np.testing.assert_allclose(np.diff(levels), 2.5, rtol=0, atol=1e-9)
    assert np.allclose((levels + 0.25) / 2.5, np.round((levels + 0.25) / 2.5), atol=1e-9)


def test_levels_are_the_decimal_values():
    assert contour_levels(0.0, 1.0, 0.1).tolist() == [
        0.0,
        0.1,
        0.2,
        0.3,
        0.4,
        0.5,
        0.6,
        0.7,
        0.8,
        0.9,
        1.0,
    ]
    assert contour_levels(10.05, 10.31, 0.1, base=0.05).tolist() == [10.05, 10.15, 10.25]
    # the levels are the doubles a text file's decimals read as, so such z hit them exactly
    levels = contour_levels(100.0, 101.1, 0.1)
    assert [float(f"{100 + k / 10:.1f}") for k in range(12)] == levels.tolist()


# --- cones ------------------------------------------------------------------------------------


def cone_points(rng, sign=1.0, rings=12, radius=10.0):
    pts = [(0.0, 0.0)]
    for r in np.linspace(radius / rings, radius, rings):
        m = max(6, int(2 * math.pi * r / (radius / rings)))
        phase = rng.uniform(0, 2 * math.pi)
        ang = phase + np.arange(m) * 2 * math.pi / m
        pts.extend(zip(r * np.cos(ang), r * np.sin(ang), strict=True))
    pts = np.array(pts)
    pts[1:] += rng.normal(0, 0.02, pts[1:].shape)
    return tinbuild.triangulate(np.c_[pts, sign * np.hypot(pts[:, 0], pts[:, 1])])


def segment_distance_to_origin(p, q):
    d = q - p
    s = np.clip(-np.dot(p, d) / np.dot(d, d), 0.0, 1.0)
    return float(np.hypot(*(p + s * d)))


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_cone_contours_are_closed_circles_within_the_linear_error(rng, sign):
    tin = cone_points(rng, sign)
    lines = contour_lines(tin, 1.3, base=0.0)
    check_contours(tin, lines)
    n = len(tin.points)
    pts = tin.points
    levels = [lv for lv in lines.levels if 0 < abs(lv) < 9.5]
    assert len(levels) >= 6
    for level in levels:
        idx = np.flatnonzero(lines.elev == level)
        assert len(idx) == 1, f"one line per level, got {len(idx)} at {level}"
        i = idx[0]
        assert lines.closed[i]
        xy = lines.xy[lines.starts[i] : lines.starts[i + 1]]
        nodes = lines.nodes[lines.starts[i] : lines.starts[i + 1]]
        assert np.array_equal(xy[0], xy[-1])
        # orientation: the higher ground on the left, so CCW around a hill (z = -r)
        area = 0.5 * np.sum(xy[:-1, 0] * xy[1:, 1] - xy[1:, 0] * xy[:-1, 1])
        assert (area > 0) == (sign < 0)
        # r is convex: on an edge pq its linear interpolant is >= r and exceeds it by at most
        # h^2 / 8 * max curvature, and the curvature of r is 1 / distance to the apex
        target = abs(level)
        for p, node in zip(xy, nodes, strict=True):
            u, w = tin.edge_table[node - n, :2]
            h = float(np.hypot(*(pts[w, :2] - pts[u, :2])))
            dmin = segment_distance_to_origin(pts[u, :2], pts[w, :2])
            bound = h * h / (8 * dmin)
            rho = float(np.hypot(*p))
            assert -1e-9 <= target - rho <= bound + 1e-9


# --- vertices exactly at a level --------------------------------------------------------------


def grid_tin(zfun, nx=9, ny=9):
    x, y = np.meshgrid(np.arange(nx, dtype=float), np.arange(ny, dtype=float))
    x, y = x.ravel(), y.ravel()
    return tinbuild.triangulate(np.c_[x, y, zfun(x, y)])


def test_integer_grid_at_integer_levels_has_no_zero_length_or_duplicate_piece(rng):
    x, y = np.meshgrid(np.arange(20.0), np.arange(20.0))
    z = rng.integers(0, 5, x.size).astype(float)
    tin = tinbuild.triangulate(np.c_[x.ravel(), y.ravel(), z])
    lines = contour_lines(tin, 1.0)
    assert lines.loops > 0 and lines.cancelled > 0  # the traps are there
    check_contours(tin, lines)


def test_summit_and_crest_exactly_at_a_level_draw_nothing():
    summit = grid_tin(lambda x, y: np.where((x == 4) & (y == 4), 1.0, 0.0))
    assert len(contour_lines(summit, 1.0)) == 0
    crest = grid_tin(lambda x, y: np.where(x == 4, 1.0, 0.0))
    c = contour_lines(crest, 1.0)
    assert len(c) == 0 and c.cancelled > 0
    # a square dyke at the level, lower inside and outside: its sides draw nothing; a corner
    # triangle whose three vertices are on the dyke is a flat area at the level: outlined
    ring = grid_tin(lambda x, y: np.where(np.maximum(abs(x - 4), abs(y - 4)) == 2, 1.0, 0.0))
    c = contour_lines(ring, 1.0)
    check_contours(ring, c)
    assert len(c) <= 4 and c.closed.all() and c.cancelled > 0
    flat = {frozenset(t) for t in ring.triangles.tolist() if (ring.points[t, 2] == 1).all()}
    for i in range(len(c)):
        nodes = c.nodes[c.starts[i] : c.starts[i + 1]]
        assert len(nodes) == 4 and frozenset(nodes.tolist()) in flat
    valley = grid_tin(lambda x, y: np.where(x == 4, 0.0, 1.0))
    c = contour_lines(valley, 1.0)  # the outline of the ground >= 1: along x = 3 and x = 5
    check_contours(valley, c)
    assert sorted(np.unique(c.xy[:, 0]).tolist()) == [3.0, 5.0]


def test_plateau_at_a_level_is_outlined_where_it_meets_lower_ground():
    tin = grid_tin(lambda x, y: np.where(x >= 4, 1.0, 0.0))
    c = contour_lines(tin, 1.0)
    check_contours(tin, c)
    assert len(c) == 1 and not c.closed[0]
    xyz = c.coords(0)
    assert np.all(xyz[:, 0] == 4.0)
    assert xyz[:, 1].tolist() == [8.0, 7.0, 6.0, 5.0, 4.0, 3.0, 2.0, 1.0, 0.0]  # higher on left


def test_two_hills_joined_by_a_crest_at_the_level_give_two_closed_lines():
    def z(x, y):
        hill_a = (x >= 1) & (x <= 2) & (y >= 1) & (y <= 3)
        hill_b = (x >= 6) & (x <= 7) & (y >= 1) & (y <= 3)
        crest = (y == 2) & (x >= 3) & (x <= 5)
        return np.where(hill_a | hill_b | crest, 1.0, 0.0)

    tin = grid_tin(z, nx=9, ny=5)
    c = contour_lines(tin, 1.0)
    check_contours(tin, c)
    assert len(c) == 2 and c.closed.all()
    for i in range(2):
        xs = c.coords(i)[:, 0]
        assert xs.max() <= 3.0 or xs.min() >= 5.0


# --- trimmed TINs -----------------------------------------------------------------------------


def test_trimmed_tin_lines_end_at_the_trimmed_boundary(rng):
    tin, _ = plane_tin(rng, n=400)
    centre = tin.points[tin.triangles, :2].mean(axis=1)
    keep = np.hypot(centre[:, 0] - 50, centre[:, 1] - 50) < 30  # a disc out of the square
    lines = contour_lines(tin, 5.0, keep=keep)
    check_contours(tin, lines, keep=keep)
    full = contour_lines(tin, 5.0)
    assert len(lines) > 0
    n = len(tin.points)
    hull_edges = set(tin.hull_table[:, 0].tolist())
    for i in range(len(lines)):
        nodes = lines.nodes[lines.starts[i] : lines.starts[i + 1]]
        ends = [int(nodes[0]) - n, int(nodes[-1]) - n]
        assert not hull_edges & set(ends)  # the ends are on the disc's edge, not on the hull
        xy = lines.xy[lines.starts[i] : lines.starts[i + 1]]
        assert np.hypot(xy[:, 0] - 50, xy[:, 1] - 50).max() < 30 + 10
    assert len(lines.xy) < len(full.xy)


# --- errors -----------------------------------------------------------------------------------


@pytest.mark.parametrize("interval", [0.0, -1.0, math.nan, math.inf, "abc"])
def test_bad_interval(rng, interval):
    tin, _ = plane_tin(rng, n=20)
    with pytest.raises(InputError, match="interval"):
        contour_lines(tin, interval)


def test_bad_base_too_many_levels_and_no_z(rng):
    tin, _ = plane_tin(rng, n=20)
    with pytest.raises(InputError, match="base"):
        contour_lines(tin, 1.0, base=math.inf)
    zrange = np.ptp(tin.points[:, 2])
    with pytest.raises(InputError, match=f"at most {MAX_LEVELS}"):
        contour_lines(tin, zrange / (2 * MAX_LEVELS))
    flat = tinbuild.triangulate(rng.uniform(0, 1, (10, 2)))
    with pytest.raises(InputError, match="no z"):
        contour_lines(flat, 1.0)
    with pytest.raises(InputError, match="keep"):
        contour_lines(tin, 1.0, keep=np.ones(3, dtype=bool))


# --- property test ------------------------------------------------------------------------------


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(3, 40),
    grid=st.booleans(),
    zmax=st.integers(1, 6),
    interval=st.sampled_from([0.5, 1.0, 2.0, 0.7, 1.37]),
    base=st.sampled_from([0.0, 0.5, 0.25, -1.0]),
    trim=st.booleans(),
)
def test_random_tins_every_piece_once(seed, n, grid, zmax, interval, base, trim):
    rng = np.random.default_rng(seed)
    if grid:
        xy = rng.integers(0, 7, (n, 2)).astype(float)
    else:
        xy = rng.uniform(0, 10, (n, 2))
    xy = np.unique(xy, axis=0)
    if len(xy) < 3 or np.linalg.matrix_rank(xy[1:] - xy[0]) < 2:
        return
    z = rng.integers(0, zmax + 1, len(xy)).astype(float)
    tin = tinbuild.triangulate(np.c_[xy, z])
    keep = None
    if trim:
        keep = rng.random(len(tin.triangles)) < 0.7
        if not keep.any():
            return
    lines = contour_lines(tin, interval, base=base, keep=keep)
    check_contours(tin, lines, keep=keep)
    # where no vertex is at the level: segments = crossed triangles, open ends = crossed
    # boundary edges, every edge crossing used once
    n_pts = len(tin.points)
    nb = kept_neighbors(tin, keep)
    for level in lines.levels:
        if np.any(tin.points[:, 2] == level):
            continue
        pieces = raw_pieces(tin, level, keep)
        mine = np.flatnonzero(lines.elev == level)
        segs = sum(lines.starts[i + 1] - lines.starts[i] - 1 for i in mine)
        assert segs == len(pieces)
        crossed_boundary = 0
        for t, _, _ in pieces:
            for k in range(3):
                za, zb = (tin.points[tin.triangles[t, j % 3], 2] for j in (k, k + 1))
                if nb[t, k] < 0 and (za >= level) != (zb >= level):
                    crossed_boundary += 1
        assert 2 * int(np.count_nonzero(~lines.closed[mine])) == crossed_boundary
        nodes = np.concatenate(
            [lines.nodes[lines.starts[i] : lines.starts[i + 1] - lines.closed[i]] for i in mine]
            or [np.empty(0, np.int64)]
        )
        assert len(nodes) == len(set(nodes.tolist()))
        assert np.all(nodes >= n_pts)


# --- command line -----------------------------------------------------------------------------


def write_plane_csv(path, rng, n=200):
    xy = rng.uniform(0, 100, (n, 2))
    z = 0.3 * xy[:, 0] + 0.1 * xy[:, 1]
    with open(path, "w") as f:
        f.write("x,y,z\n")
        for row in np.c_[xy, z]:
            f.write(",".join(repr(float(v)) for v in row) + "\n")
    return xy, z


def read_layer(path, layer=None):
    """(fields {name: array}, shapely geometries, CRS string) of a layer, read by pyogrio."""
    import pyogrio.raw
    import shapely

    meta, _, wkb, values = pyogrio.raw.read(os.fspath(path), layer=layer)
    fields = dict(zip(meta["fields"].tolist(), values, strict=True))
    return fields, shapely.from_wkb(wkb), meta["crs"]


def test_run_gpkg_layer_and_shapefile_sibling(tmp_path, rng):
    import pyogrio
    import shapely

    write_plane_csv(tmp_path / "p.csv", rng)
    result = run(Job(inputs=[tmp_path / "p.csv"], outputs=[tmp_path / "t.gpkg"], contours=5,
                     crs="EPSG:25832"))  # fmt: skip
    layers = [name for name, _ in pyogrio.list_layers(tmp_path / "t.gpkg")]
    assert set(layers) == {"triangles", "nodes", "edges", "hull", "contours"}
    df, geoms, crs = read_layer(tmp_path / "t.gpkg", "contours")
    assert list(df) == ["id", "elev", "closed"]
    assert len(geoms) > 0 and (df["closed"] == 0).all()
    assert df["id"].tolist() == list(range(len(geoms)))
    assert crs == "EPSG:25832"
    for elev, geom in zip(df["elev"], geoms, strict=True):
        assert geom.has_z and geom.geom_type == "LineString"
        xyz = shapely.get_coordinates(geom, include_z=True)
        assert np.all(xyz[:, 2] == elev)
        assert np.abs(0.3 * xyz[:, 0] + 0.1 * xyz[:, 1] - elev).max() < 1e-9
    gpkg_levels = set(df["elev"].tolist())
    # the layer is the Result's contours, line for line
    assert len(result.contours) == len(geoms)
    assert df["elev"].tolist() == result.contours.elev.tolist()
    check_contours(result.tin, result.contours)
    info = result.outputs[0]["contours"]
    assert info["where"] == f"{tmp_path / 't.gpkg'} layer contours" and info["lines"] == len(geoms)

    result = run(Job(inputs=[tmp_path / "p.csv"], outputs=[tmp_path / "t.shp"], contours=5,
                     contour_base=2.5))  # fmt: skip
    sibling = tmp_path / "t_contours.shp"
    assert sibling.exists() and (tmp_path / "t_contours.dbf").exists()
    assert result.written == [str(tmp_path / "t.shp"), str(sibling)]
    shp, shp_geoms, _ = read_layer(sibling)
    assert len(shp_geoms) > 0 and all(g.has_z for g in shp_geoms)
    k = (shp["elev"] - 2.5) / 5
    assert np.array_equal(k, np.round(k))
    assert set(shp["elev"].tolist()).isdisjoint(gpkg_levels)  # 2.5 + 5k vs 5k

    # the sibling is checked before any work, like the TIN's own files
    for ext in (".shp", ".shx", ".dbf", ".cpg"):
        os.unlink(tmp_path / ("t" + ext))
    before = sorted(os.listdir(tmp_path))
    job = Job(inputs=[tmp_path / "p.csv"], outputs=[tmp_path / "t.shp"], contours=5)
    with pytest.raises(OutputError, match="t_contours.shp already exists") as err:
        run(job)
    assert err.value.written == []
    assert sorted(os.listdir(tmp_path)) == before
    run(job.replace(overwrite=True))
    assert (tmp_path / "t.shp").exists()


@pytest.mark.parametrize("ext", [".geojson", ".fgb"])
def test_run_single_layer_formats_get_a_sibling(tmp_path, rng, ext):
    write_plane_csv(tmp_path / "p.csv", rng, n=60)
    result = run(Job(inputs=[tmp_path / "p.csv"], outputs=[tmp_path / ("t" + ext)], contours=10))
    df, geoms, _ = read_layer(tmp_path / f"t_contours{ext}")
    assert len(geoms) > 0 and set(df) == {"id", "elev", "closed"}
    assert all(g.has_z for g in geoms)
    assert sorted(os.listdir(tmp_path)) == sorted(["p.csv", "t" + ext, f"t_contours{ext}"])
    assert len(geoms) == len(result.contours)
    assert result.outputs[0]["contours"]["where"] == str(tmp_path / f"t_contours{ext}")


def test_cli_usage_errors_and_nothing_left_behind(tmp_path, rng, cli):
    write_plane_csv(tmp_path / "p.csv", rng, n=30)
    before = sorted(os.listdir(tmp_path))
    r = cli.run("p.csv", "-o", "d.tif", "--contours", "1", cwd=tmp_path, code=2)
    assert "vector output" in r.output
    cli.run("p.csv", "-o", "t.gpkg", "--contours", "0", cwd=tmp_path, code=2)
    cli.run(
        "p.csv", "-o", "t.gpkg", "--contours", "1", "--contour-base", "nan", cwd=tmp_path, code=2
    )
    r = cli.run(
        "p.csv", "-o", "a.fgb", "-o", "a_contours.fgb", "--contours", "1", cwd=tmp_path, code=2
    )
    assert "written twice" in r.output
    r = cli.run("p.csv", "-o", "t.shp", "--contours", "1e-9", cwd=tmp_path, code=1)
    assert "levels" in r.output
    assert sorted(os.listdir(tmp_path)) == before
    r = cli.run("p.csv", "-o", "t.fgb", "--contour-base", "1", cwd=tmp_path)
    assert "--contour-base only applies with --contours" in r.output
    assert sorted(os.listdir(tmp_path)) == sorted([*before, "t.fgb"])


def test_failed_tin_write_leaves_no_contour_file(tmp_path, rng, monkeypatch):
    import tinbuild.io.write.vector_out as vector_out

    write_plane_csv(tmp_path / "p.csv", rng, n=30)
    before = sorted(os.listdir(tmp_path))

    def failing(path, *args, **kwargs):  # the contours file is complete (temporary) by now
        raise OutputError("simulated failure")

    monkeypatch.setattr(vector_out, "write_tin", failing)
    for out in ("t.fgb", "t.shp", "t.geojson"):
        with pytest.raises(OutputError, match="simulated failure") as err:
            run(Job(inputs=[tmp_path / "p.csv"], outputs=[tmp_path / out], contours=1))
        assert err.value.written == []
        assert sorted(os.listdir(tmp_path)) == before


@pytest.mark.skipif(shutil.which("gdal_contour") is None, reason="gdal_contour not installed")
def test_same_crossings_as_gdal_contour_on_the_grid_edges(tmp_path):
    """On a grid of points, GDAL's marching squares interpolates linearly along the cell edges
    as the TIN does along its axis-parallel edges: inside the data the two vertex sets agree
    (GDAL has no diagonal crossings and extends lines half a cell beyond the data)."""
    import subprocess

    import rasterio

    nx, ny = 40, 30
    x, y = np.meshgrid(np.arange(nx, dtype=float), np.arange(ny, dtype=float))
    z = 10 * np.sin(x / 9.0 + 0.3) * np.cos(y / 7.0 + 0.1) + 0.05 * x + 0.0123
    profile = dict(driver="GTiff", width=nx, height=ny, count=1, dtype="float64")
    transform = rasterio.Affine(1.0, 0.0, -0.5, 0.0, -1.0, ny - 0.5)  # centres on the points
    with rasterio.open(tmp_path / "g.tif", "w", transform=transform, **profile) as ds:
        ds.write(z[::-1], 1)
    subprocess.run(
        ["gdal_contour", "-q", "-a", "elev", "-i", "2", "-f", "GPKG", "g.tif", "g.gpkg"],
        cwd=tmp_path,
        check=True,
    )
    fields, geoms, _ = read_layer(tmp_path / "g.gpkg")
    tin = tinbuild.triangulate(np.c_[x.ravel(), y.ravel(), z.ravel()])
    c = contour_lines(tin, 2.0)
    check_contours(tin, c)
    n = len(tin.points)
    import shapely

    assert set(fields["elev"].tolist()) == set(c.elev.tolist())
    for level in np.unique(fields["elev"]):
        theirs = np.concatenate(
            [
                shapely.get_coordinates(g)
                for g, e in zip(geoms, fields["elev"], strict=True)
                if e == level
            ]
        )
        inside = (theirs >= 0).all(axis=1) & (theirs[:, 0] <= nx - 1) & (theirs[:, 1] <= ny - 1)
        theirs = np.unique(theirs[inside], axis=0)
        sel = np.flatnonzero(c.elev == level)
        xy = np.concatenate([c.xy[c.starts[i] : c.starts[i + 1]] for i in sel])
        nodes = np.concatenate([c.nodes[c.starts[i] : c.starts[i + 1]] for i in sel])
        p, q = (tin.points[tin.edge_table[nodes - n, j], :2] for j in (0, 1))
        mine = np.unique(xy[(p[:, 0] == q[:, 0]) | (p[:, 1] == q[:, 1])], axis=0)
        assert len(mine) == len(theirs) > 0
        d = np.hypot(*(theirs[:, None, :] - mine[None, :, :]).transpose(2, 0, 1))
        assert d.min(axis=1).max() < 1e-9 and d.min(axis=0).max() < 1e-9


def test_real_lidar_trimmed(tmp_path):
    """simple.las (PDAL's test data; z in hundredths, so some vertices sit exactly on levels),
    trimmed with --concavity auto: every invariant holds against brute force."""
    from tinbuild.io.read.readers import read_points
    from tinbuild.trim import trim

    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    cloud = read_points([os.path.join(repo, "sample_data", "simple.las")])
    tin = tinbuild.triangulate(cloud.xyz)
    keep, report = trim(tin.points, tin.triangles, tin.neighbors, concavity="auto", clip=None)
    assert report.removed_concavity > 0
    lines = contour_lines(tin, 2.5, keep=keep)
    assert np.isin(tin.points[:, 2], lines.levels).any()
    assert len(lines) > 100 and lines.closed.any() and not lines.closed.all()
    check_contours(tin, lines, keep=keep)


def test_run_contours_follow_the_trimmed_tin(tmp_path, rng):
    import shapely

    xy, z = write_plane_csv(tmp_path / "p.csv", rng, n=300)
    with open(tmp_path / "p.csv", "a") as f:  # two far outliers make long hull slivers
        f.write("500.0,50.0,155.0\n-400.0,50.0,-115.0\n")
    result = run(Job(inputs=[tmp_path / "p.csv"], outputs=[tmp_path / "t.gpkg"], contours=5,
                     concavity="auto"))  # fmt: skip
    fields, lines, _ = read_layer(tmp_path / "t.gpkg", "contours")
    _, hull, _ = read_layer(tmp_path / "t.gpkg", "hull")
    area = shapely.union_all(hull)
    assert area.bounds[0] > -100 and area.bounds[2] < 200  # the outliers were peeled off
    assert len(lines) > 0
    edge = area.boundary
    for line, closed in zip(lines, fields["closed"], strict=True):
        assert shapely.covers(shapely.buffer(area, 1e-9), line)
        if not closed:
            ends = shapely.points(shapely.get_coordinates(line)[[0, -1]])
            assert shapely.distance(ends, edge).max() < 1e-9
    # the Result's contours are traced on the kept triangles
    assert result.trim_report.removed_concavity > 0 and len(result.contours) == len(lines)
    check_contours(result.tin, result.contours, keep=result.keep)


def test_contours_with_z_near_1e308_have_finite_vertices(rng):
    # z[w] - z[u] overflowed to inf on edges from -1.7e308 to 1.7e308: (level - z[u]) / inf
    # put the vertex on u, and level - z[u] = inf too gave NaN coordinates
    from fractions import Fraction

    xy = rng.uniform(0, 100, (120, 2))
    z = np.where(rng.random(120) < 0.5, -1.7e308, 1.7e308)
    tin = tinbuild.triangulate(np.c_[xy, z])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        c = contour_lines(tin, 2.5e307)
    assert len(c) > 0 and np.isfinite(c.xy).all()
    n = len(tin.points)
    line = c.line_of_vertex
    for p, node, level in zip(c.xy, c.nodes, c.elev[line], strict=True):
        if node < n:
            continue
        u, w = tin.edge_table[node - n, :2]
        if tin.points[u, 2] > tin.points[w, 2]:
            u, w = w, u
        zu, zw = Fraction(tin.points[u, 2]), Fraction(tin.points[w, 2])
        s = float((Fraction(level) - zu) / (zw - zu))
        assert 0 < s < 1
        np.testing.assert_allclose(
            p, tin.points[u, :2] + s * (tin.points[w, :2] - tin.points[u, :2])
        )
