"""The DEM rasteriser: values at cell centres, the tie rule, nodata, windows."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest
from affine import Affine
from scipy.interpolate import LinearNDInterpolator

import tinbuild
from dem_support import DATA, closed_contains, scipy_tin
from tinbuild.errors import InputError, VerificationError
from tinbuild.grid import GridSpec, cell_centers, iter_windows
from tinbuild.rasterize import Rasterizer, rasterize


def _centres_mesh(grid):
    x, y = cell_centers(grid)
    return np.meshgrid(x, y)


def _compare_with_scipy(points, grid, rtol=1e-9):
    """Rasterise scipy's own triangulation and compare with LinearNDInterpolator on it."""
    tin, d = scipy_tin(points)
    got = rasterize(tin, grid, dtype="float64", nodata=np.nan)
    X, Y = _centres_mesh(grid)
    ref = LinearNDInterpolator(d, points[:, 2])(X, Y)
    valid_got = ~np.isnan(got)
    valid_ref = ~np.isnan(ref)
    # scipy's point location accepts centres within ~1e-13 (relative) outside the hull; ours is
    # exact. Any disagreement must be such a centre, on the hull boundary to rounding.
    differ = valid_got != valid_ref
    assert differ.sum() <= max(2, valid_ref.sum() // 100_000)
    both = valid_got & valid_ref
    assert both.sum() > 0.5 * grid.n_cells
    scale = np.abs(points[:, 2]).max()
    np.testing.assert_allclose(got[both], ref[both], rtol=rtol, atol=rtol * scale)
    return got, ref


def test_plane_is_reproduced_exactly():
    rng = np.random.default_rng(42)
    n = 3000
    x = 500_000.0 + rng.uniform(0, 1000, n)
    y = 4_200_000.0 + rng.uniform(0, 800, n)
    z = 0.37 * (x - 500_000.0) - 1.2 * (y - 4_200_000.0) + 250.0
    tin = tinbuild.triangulate(np.column_stack([x, y, z]))
    grid = GridSpec.from_options(points_xy=tin.points, res=5.0)
    got = rasterize(tin, grid, dtype="float64", nodata=np.nan)
    X, Y = _centres_mesh(grid)
    plane = 0.37 * (X - 500_000.0) - 1.2 * (Y - 4_200_000.0) + 250.0
    inside = ~np.isnan(got)
    assert inside.mean() > 0.9
    # float rounding only: z is ~1e3, coordinates ~1e6 (their ulp is 1e-10)
    np.testing.assert_allclose(got[inside], plane[inside], rtol=0, atol=1e-8)


def test_values_match_linear_nd_interpolator_random():
    rng = np.random.default_rng(7)
    n = 5000
    pts = np.column_stack(
        [rng.uniform(-50, 50, n), rng.uniform(10, 90, n), rng.normal(100.0, 20.0, n)]
    )
    grid = GridSpec.from_options(points_xy=pts, res=0.37)
    _compare_with_scipy(pts, grid)


def test_values_match_linear_nd_interpolator_real_dem():
    """Points sampled (with jitter) from the Luxembourg DEM cells that have data."""
    import rasterio

    with rasterio.open(DATA / "terra_elev_luxembourg.tif") as ds:
        elev = ds.read(1, masked=True)
        t = ds.transform
    rows, cols = np.nonzero(~elev.mask)
    rng = np.random.default_rng(3)
    jitter = rng.uniform(-0.4, 0.4, (rows.size, 2))
    x = t.c + t.a * (cols + 0.5 + jitter[:, 0])
    y = t.f + t.e * (rows + 0.5 + jitter[:, 1])
    pts = np.column_stack([x, y, elev.compressed().astype(np.float64)])
    grid = GridSpec.from_options(points_xy=pts, res=t.a / 3.0)
    got, _ = _compare_with_scipy(pts, grid)
    assert np.nanmax(got) <= elev.max() and np.nanmin(got) >= elev.min()


def test_values_match_linear_nd_interpolator_lidar():
    laspy = pytest.importorskip("laspy")
    las = laspy.read(DATA / "autzen_trim.laz")
    ground = np.asarray(las.classification) == 2
    pts = np.column_stack([las.x[ground], las.y[ground], las.z[ground]]).astype(np.float64)
    _, first = np.unique(pts[:, :2], axis=0, return_index=True)
    pts = pts[np.sort(first)]
    grid = GridSpec.from_options(points_xy=pts, res=10.0)
    _compare_with_scipy(pts, grid)


def test_tinbuild_triangulation_gives_scipy_values_on_unique_delaunay():
    """Random points: the Delaunay TIN is unique, so tinbuild's and scipy's triangles agree."""
    rng = np.random.default_rng(11)
    pts = np.column_stack(
        [rng.uniform(0, 10, 2000), rng.uniform(0, 10, 2000), rng.normal(size=2000)]
    )
    tin = tinbuild.triangulate(pts)
    ours = {tuple(sorted(t)) for t in tin.triangles.tolist()}
    ref_tin, d = scipy_tin(tin.points)
    assert ours == {tuple(sorted(t)) for t in ref_tin.triangles.tolist()}
    grid = GridSpec.from_options(points_xy=tin.points, res=0.05)
    got = rasterize(tin, grid, dtype="float64", nodata=np.nan)
    X, Y = _centres_mesh(grid)
    ref = LinearNDInterpolator(d, tin.points[:, 2])(X, Y)
    both = ~np.isnan(got) & ~np.isnan(ref)
    assert (np.isnan(got) != np.isnan(ref)).sum() <= 2
    np.testing.assert_allclose(got[both], ref[both], rtol=1e-9, atol=1e-9)


def _lattice_tin(k, seed, use_scipy):
    rng = np.random.default_rng(seed)
    gx, gy = np.meshgrid(np.arange(k + 1.0), np.arange(k + 1.0))
    pts = np.column_stack([gx.ravel(), gy.ravel(), rng.normal(size=gx.size)])
    if use_scipy:
        tin, _ = scipy_tin(pts)
        return tin
    return tinbuild.triangulate(pts)


def _exact_owner_check(tin, grid, owner, claimable):
    """Every claimable centre owned once by a triangle containing it; no other centre owned."""
    x, y = cell_centers(grid)
    assert np.array_equal(owner >= 0, claimable)
    for r, c in zip(*np.nonzero(owner >= 0), strict=True):
        assert closed_contains(tin.points, tin.triangles[owner[r, c]], x[c], y[r])


@pytest.mark.parametrize("use_scipy", [False, True])
@pytest.mark.parametrize("res", [1.0, 0.5, 0.25])
def test_centres_on_edges_and_vertices_claimed_exactly_once(use_scipy, res):
    """An integer lattice: centres on vertices (res 1), on edges and diagonals (0.5, 0.25).

    A double claim raises VerificationError inside rasterize, so passing means none happened.
    """
    k = 8
    tin = _lattice_tin(k, 5, use_scipy)
    half = res / 2
    grid = GridSpec.from_options(res=res, bounds=(-1 - half, -1 - half, k + 1 + half, k + 1 + half))
    values, owner = rasterize(tin, grid, dtype="float64", return_owner=True)
    x, y = cell_centers(grid)
    X, Y = np.meshgrid(x, y)
    claimable = (X >= 0) & (X <= k) & (Y >= 0) & (Y <= k)
    assert claimable.sum() == (int(k / res) + 1) ** 2
    _exact_owner_check(tin, grid, owner, claimable)
    assert (values[~claimable] == -9999.0).all()
    # on a vertex the value is the vertex's z
    on_vertex = claimable & (X == np.round(X)) & (Y == np.round(Y))
    z = tin.points[:, 2]
    lookup = {(p[0], p[1]): p[2] for p in tin.points.tolist()}
    for r, c in zip(*np.nonzero(on_vertex), strict=True):
        assert values[r, c] == pytest.approx(lookup[(x[c], y[r])], abs=1e-12 * np.abs(z).max())


@pytest.mark.parametrize("scale", [2.0**-30, 2.0**30, 1e-9, 1e9])
def test_tie_rule_at_any_scale(scale):
    """The lattice scaled (exactly by powers of two, inexactly by 1e-9 / 1e9) and offset: still
    every centre of the closed hull claimed once and only those (exact rational check)."""
    k = 6
    rng = np.random.default_rng(4)
    offset = 1000.0 * scale
    g1 = np.arange(k + 1.0) * scale + offset
    gx, gy = np.meshgrid(g1, g1)
    pts = np.column_stack([gx.ravel(), gy.ravel(), rng.normal(size=gx.size)])
    tin = tinbuild.triangulate(pts)
    res = 0.5 * scale
    lo, hi = g1[0] - 1.25 * scale, g1[-1] + 1.25 * scale
    grid = GridSpec.from_options(res=res, bounds=(lo, lo, hi, hi))
    _, owner = rasterize(tin, grid, dtype="float64", return_owner=True)
    x, y = cell_centers(grid)
    from dem_support import closed_contains

    # exact brute force: is the centre in the closed union of the triangles?
    claimable = np.array(
        [
            [any(closed_contains(tin.points, t, x[c], y[r]) for t in tin.triangles) for c in
             range(grid.width)]
            for r in range(grid.height)
        ]
    )  # fmt: skip
    assert claimable.sum() >= (2 * k - 1) ** 2
    assert np.array_equal(owner >= 0, claimable)
    for r, c in zip(*np.nonzero(owner >= 0), strict=True):
        assert closed_contains(tin.points, tin.triangles[owner[r, c]], x[c], y[r])


def _claimable_exact(tin, grid, keep, scale):
    """Centres in the closed union of the kept triangles; coordinates * scale are integers."""
    x, y = cell_centers(grid)
    X, Y = (np.rint(v * scale).astype(np.int64) for v in np.meshgrid(x, y))
    P = np.rint(tin.points[:, :2] * scale).astype(np.int64)
    assert np.array_equal(P / scale, tin.points[:, :2])
    claimable = np.zeros(grid.shape, dtype=bool)
    for t in np.flatnonzero(keep):
        a, b, c = P[tin.triangles[t]]
        inside = np.ones(grid.shape, dtype=bool)
        for u, v in ((a, b), (b, c), (c, a)):
            inside &= (v[0] - u[0]) * (Y - u[1]) - (v[1] - u[1]) * (X - u[0]) >= 0
        claimable |= inside
    return claimable


def test_trimmed_triangles_are_nodata_and_their_boundary_is_kept():
    k = 10
    tin = _lattice_tin(k, 9, False)
    rng = np.random.default_rng(2)
    keep = rng.random(len(tin.triangles)) > 0.35
    grid = GridSpec.from_options(res=0.5, bounds=(-0.25, -0.25, k + 0.25, k + 0.25))
    values, owner = rasterize(tin, grid, keep=keep, dtype="float64", return_owner=True)
    claimable = _claimable_exact(tin, grid, keep, 4)
    assert 0 < claimable.sum() < grid.n_cells
    assert np.array_equal(owner >= 0, claimable)
    assert keep[owner[owner >= 0]].all()
    assert (values[owner < 0] == -9999.0).all()
    _exact_owner_check(tin, grid, owner, claimable)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("trim", [False, True])
def test_centres_on_edges_of_any_slope(seed, trim):
    """Random integer points: many centres (multiples of 0.5) lie exactly on edges of every
    slope and on vertices; each centre of the closed kept region is claimed once, no other."""
    rng = np.random.default_rng(seed)
    xy = np.unique(rng.integers(0, 25, (120, 2)), axis=0).astype(np.float64)
    pts = np.column_stack([xy, rng.normal(size=len(xy))])
    tin = tinbuild.triangulate(pts)
    keep = rng.random(len(tin.triangles)) > 0.3 if trim else np.ones(len(tin.triangles), bool)
    grid = GridSpec.from_options(res=0.5, bounds=(-0.75, -0.75, 25.25, 25.25))
    values, owner = rasterize(tin, grid, keep=keep, dtype="float64", return_owner=True)
    claimable = _claimable_exact(tin, grid, keep, 4)
    assert np.array_equal(owner >= 0, claimable)
    assert keep[owner[owner >= 0]].all()
    _exact_owner_check(tin, grid, owner, claimable)
    # and the value is the owner's plane (barycentric coordinates, solved independently)
    x, y = cell_centers(grid)
    for r, c in list(zip(*np.nonzero(owner >= 0), strict=True))[::7]:
        i0, i1, i2 = tin.triangles[owner[r, c]]
        p0, p1, p2 = tin.points[[i0, i1, i2]]
        m = np.array([[p1[0] - p0[0], p2[0] - p0[0]], [p1[1] - p0[1], p2[1] - p0[1]]])
        u, v = np.linalg.solve(m, [x[c] - p0[0], y[r] - p0[1]])
        expected = p0[2] + u * (p1[2] - p0[2]) + v * (p2[2] - p0[2])
        assert values[r, c] == pytest.approx(expected, abs=1e-9)


@pytest.mark.parametrize("use_scipy", [False, True])
def test_pdal_faceraster_basic(use_scipy):
    """PDAL's FaceRasterTest.basic: either diagonal of the cocircular quad is valid."""
    expected = json.loads((DATA / "faceraster_basic_expected.json").read_text())
    rows = np.loadtxt(DATA / "hagtest.txt", skiprows=1)
    ground = rows[rows[:, 3] == 2][:, :3]
    tin = scipy_tin(ground)[0] if use_scipy else tinbuild.triangulate(ground)
    g = expected["grid_as_deduced"]
    left, bottom, res = g["origin_x_lower_left"], g["origin_y_lower_left"], g["resolution"]
    grid = GridSpec.from_options(
        res=res, bounds=(left, bottom, left + g["width"] * res, bottom + g["height"] * res)
    )
    got = rasterize(tin, grid, nodata=-9999.0, dtype="float64")
    candidates = [
        np.array(expected["expected_rows_top_to_bottom"], dtype=float),
        np.array(expected["alternative_valid_rows_other_diagonal"], dtype=float),
    ]
    matches = [np.allclose(got, c, rtol=0, atol=expected["tolerance"]) for c in candidates]
    assert any(matches), got


def test_windows_assemble_to_the_full_grid():
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(0, 30, 800), rng.uniform(0, 20, 800), rng.normal(size=800)])
    tin = tinbuild.triangulate(pts)
    grid = GridSpec.from_options(points_xy=tin.points, res=0.1)
    full = rasterize(tin, grid)
    # an arbitrary window through the public function
    part = rasterize(tin, grid, window=(17, 33, 50, 91))
    assert np.array_equal(part, full[17:67, 33:124])
    # regular windows with the triangle-to-window index, tiles of 37 x 29 cells
    r = Rasterizer(tin, grid, window_shape=(37, 29))
    out = np.empty_like(full)
    count = 0
    for w in iter_windows(grid, max_cells=37 * 29, align=(37, 29)):
        assert w.height * w.width <= 37 * 29
        out[w.toslices()] = r.render(w)[0]
        count += 1
    assert count == -(-grid.height // 37) * -(-grid.width // 29)
    assert np.array_equal(out, full)


def test_nodata_nan_and_outside_hull():
    pts = np.array([[0, 0, 1.0], [10, 0, 2.0], [0, 10, 3.0]])
    tin = tinbuild.triangulate(pts)
    grid = GridSpec.from_options(res=1.0, bounds=(-5, -5, 15, 15))
    got = rasterize(tin, grid, nodata=np.nan)
    assert got.dtype == np.float32
    X, Y = _centres_mesh(grid)
    inside = (X >= 0) & (Y >= 0) & (X + Y <= 10)
    assert np.array_equal(~np.isnan(got), inside)
    np.testing.assert_allclose(got[inside], (1 + 0.1 * X + 0.2 * Y)[inside], rtol=1e-6)


def test_bad_inputs_raise_typed_errors():
    pts = np.array([[0, 0, 1.0], [10, 0, 2.0], [0, 10, 3.0], [10, 10, 4.0]])
    tin = tinbuild.triangulate(pts)
    grid = GridSpec.from_options(res=1.0, bounds=(0, 0, 10, 10))
    with pytest.raises(InputError, match="keep"):
        rasterize(tin, grid, keep=np.ones(5, dtype=bool))
    with pytest.raises(InputError, match="dtype"):
        rasterize(tin, grid, dtype="int16")
    with pytest.raises(InputError, match="representable"):
        rasterize(tin, grid, nodata=1e300)
    with pytest.raises(InputError, match="window"):
        rasterize(tin, grid, window=(5, 5, 10, 10))
    with pytest.raises(InputError, match="no z"):
        rasterize(tinbuild.triangulate(pts[:, :2]), grid)
    cw = SimpleNamespace(points=pts, triangles=np.array([[0, 2, 1]], dtype=np.int32))
    with pytest.raises(VerificationError, match="counter-clockwise"):
        rasterize(cw, grid)
    twice = SimpleNamespace(
        points=pts,
        triangles=np.array([[0, 1, 2], [0, 1, 2]], dtype=np.int32),
        neighbors=np.full((2, 3), -1, dtype=np.int32),
    )
    with pytest.raises(VerificationError, match="overlapping"):
        rasterize(twice, grid)


def test_south_up_or_rotated_grid_rejected():
    with pytest.raises(InputError, match="north-up"):
        GridSpec(Affine(1, 0, 0, 0, 1, 0), 10, 10)
    with pytest.raises(InputError, match="rotated"):
        GridSpec(Affine(1, 0.1, 0, 0, -1, 0), 10, 10)


def test_hull_sides_equal_the_neighbour_boundary():
    """The untrimmed boundary from the hull table is the neighbour-derived one."""
    from tinbuild.kernels.raster import boundary_edges
    from tinbuild.rasterize import _hull_sides, tin_neighbors

    rng = np.random.default_rng(12)
    gx, gy = np.meshgrid(np.arange(7.0), np.arange(5.0))  # collinear hull points
    lattice = np.column_stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)])
    for pts in (rng.uniform(0, 1, (500, 3)), lattice):
        tin = tinbuild.triangulate(pts)
        hull = _hull_sides(tin, tin.triangles)
        assert hull is not None
        keep = np.ones(len(tin.triangles), dtype=bool)
        ref = boundary_edges(tin.triangles, tin_neighbors(tin, tin.triangles), keep)
        assert sorted(map(tuple, hull.tolist())) == sorted(map(tuple, ref.tolist()))
        assert len(hull) == len(tin.hull_table)


def _renumbered(tin, rng):
    """The same triangles with other point ids, another triangle order and other first
    vertices (a TIN of another run, a tile), as a plain object with points and triangles."""
    perm = rng.permutation(len(tin.points))
    new_id = np.empty_like(perm)
    new_id[perm] = np.arange(len(perm))
    tris = new_id[tin.triangles][rng.permutation(len(tin.triangles))]
    shift = rng.integers(0, 3, len(tris))
    tris = np.stack([np.roll(t, -s) for t, s in zip(tris, shift, strict=True)])
    return SimpleNamespace(points=tin.points[perm], triangles=tris.astype(np.int32))


@pytest.mark.parametrize("res", [0.37, 1.0])
def test_dem_cells_do_not_depend_on_triangle_numbering_or_first_vertex(rng, res):
    # a cell's plane came from the triangle's first vertex as the table listed it: the same
    # triangles in another TIN (a tile and the whole run) gave cells an ulp apart
    xyz = np.column_stack([rng.uniform(0, 60, 400) + 612_345.6, rng.uniform(0, 40, 400) + 5.7e6,
                           rng.normal(300, 20, 400)])  # fmt: skip
    tin = tinbuild.triangulate(xyz)
    grid = GridSpec.from_options(points_xy=tin.points, res=res, tap=True)
    ref, ref_owner = rasterize(tin, grid, dtype="float64", return_owner=True)
    other = _renumbered(tin, rng)
    got, owner = rasterize(other, grid, dtype="float64", return_owner=True)
    assert (ref_owner >= 0).sum() > 0.5 * grid.n_cells
    assert np.array_equal(owner >= 0, ref_owner >= 0)
    assert ref.tobytes() == got.tobytes()
    # the same triangle claims each cell
    key = np.sort(tin.points[tin.triangles][:, :, :2].reshape(-1, 6), axis=1)
    okey = np.sort(other.points[other.triangles][:, :, :2].reshape(-1, 6), axis=1)
    data = ref_owner >= 0
    assert np.array_equal(key[ref_owner[data]], okey[owner[data]])


def test_facet_values_do_not_depend_on_the_first_vertex(rng):
    from tinbuild.attributes import triangle_attributes
    from tinbuild.derived import DerivedOptions, facet_values

    xyz = np.column_stack([rng.uniform(0, 60, 300) + 612_345.6, rng.uniform(0, 40, 300) + 5.7e6,
                           rng.normal(300, 20, 300)])  # fmt: skip
    tin = tinbuild.triangulate(xyz)
    rolled = np.roll(tin.triangles, 1, axis=1)
    for name in ("slope", "aspect", "hillshade"):
        a = facet_values(tin.points, tin.triangles, name, DerivedOptions())
        b = facet_values(tin.points, rolled, name, DerivedOptions())
        assert a.tobytes() == b.tobytes(), name
    a, b = triangle_attributes(tin.points, tin.triangles), triangle_attributes(tin.points, rolled)
    for name, values in a.items():
        assert values.tobytes() == b[name].tobytes(), name


def test_float32_dem_of_elevations_beyond_its_range_is_an_error_not_inf(tmp_path):
    """A float32 DEM of |z| > 3.4e38 silently got cells of inf."""
    from tinbuild import triangulate
    from tinbuild.io.write.raster_out import write_dem

    pts = np.array([[0, 0, 1e300], [10, 0, 2e300], [0, 10, 3e300], [10, 10, 1.5e300]])
    tin = triangulate(pts)
    grid = GridSpec.from_options(points_xy=pts, res=1.0)
    with pytest.raises(InputError, match="do not fit a float32 DEM .* dtype float64") as err:
        write_dem(tmp_path / "d.tif", tin, grid)
    assert err.value.param == "dtype" and list(tmp_path.iterdir()) == []
    info = write_dem(tmp_path / "d64.tif", tin, grid, dtype="float64")
    assert info["cells_with_data"] == 100


def test_z_differences_beyond_float64_are_an_error_not_silent_nodata(tmp_path):
    """Triangles from -1.7e308 to 1.7e308 (gradient overflows) left their cells nodata silently."""
    from tinbuild import triangulate
    from tinbuild.io.write.raster_out import write_dem

    pts = np.array([[0, 0, -1.7e308], [10, 0, 1.7e308], [0, 10, 1.7e308], [10, 10, -1.7e308]])
    tin = triangulate(pts)
    grid = GridSpec.from_options(points_xy=pts, res=1.0)
    with pytest.raises(InputError, match="z differences beyond the float64 range"):
        write_dem(tmp_path / "d.tif", tin, grid, dtype="float64")
    assert list(tmp_path.iterdir()) == []


def _render_with_int64_tables(r, window):
    """The window through the kernel with the int64 triangle ids, cell boxes and item lists
    that the Rasterizer held before it made them int32."""
    from tinbuild.grid import GridWindow

    win = GridWindow(*window)
    values = np.full((win.height, win.width), -9999.0)
    owner = np.full((win.height, win.width), -1, dtype=np.int32)
    tris, edges = r._lists(win)
    r._K.rasterize_window(
        r.points, r.triangles, r.rot,
        None if r.tri_ids is None else r.tri_ids.astype(np.int64),
        r.tri_ranges.astype(np.int64), tris.astype(np.int64), r.edges,
        r.edge_ranges.astype(np.int64), edges.astype(np.int64), r.a, r.xoff, r.e, r.yoff,
        win.row_off, win.col_off, r.nbands, values, owner,
    )  # fmt: skip
    return values, owner


@pytest.mark.parametrize("source", ["random", "random_trimmed", "mvk-thin.las"])
def test_int32_cell_boxes_give_the_cells_of_int64_ones(source):
    """The cell boxes (k, 4), triangle ids and window item lists were int64, 48 bytes a
    triangle: now int32 (GDAL's sizes, and the Tin's ids, are int32). Every cell and owner is
    the same, bit for bit, in the indexed windows and in unaligned ones (``_select``)."""
    if source.startswith("random"):
        rng = np.random.default_rng(21)
        pts = np.column_stack([rng.random(20000) * 900 + 4e5, rng.random(20000) * 700 + 5e6,
                               rng.random(20000) * 40])  # fmt: skip
    else:
        from tinbuild.io.read.readers import read_points

        pts = np.array(read_points([str(DATA / source)]).xyz)
    tin = tinbuild.triangulate(pts)
    keep = None
    if source.endswith("trimmed"):
        keep = np.random.default_rng(3).random(len(tin.triangles)) > 0.3
    grid = GridSpec.from_options(points_xy=pts[:, :2], res=2.3)
    r = Rasterizer(tin, grid, keep=keep, window_shape=(128, 128))
    assert r.tri_ranges.dtype == r.edge_ranges.dtype == np.int32
    assert (r.tri_ids is None) == (keep is None)
    assert r.tri_ids is None or r.tri_ids.dtype == np.int32
    assert r._tri_csr[1].dtype == np.int32
    h, w = grid.height, grid.width
    # (row_off, col_off, height, width): the whole grid, an indexed window, an unaligned one
    for window in [(0, 0, h, w), (128, 128, min(128, h - 128), min(128, w - 128)),
                   (37, 51, h - 70, w - 60)]:  # fmt: skip
        got, got_owner, _ = r.render(window, dtype="float64")
        want, want_owner = _render_with_int64_tables(r, window)
        assert np.array_equal(got.view(np.int64), want.view(np.int64))
        assert np.array_equal(got_owner, want_owner)
    assert (got_owner >= 0).sum() > 1000
