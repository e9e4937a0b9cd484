"""Simplified TINs (--z-tolerance, --max-points; tinbuild.simplification, kernels/simplify.py).

The guarantee is checked independently of the kernel: exactly (rational arithmetic) on small
real DEMs, and with the TIN's own interpolation on larger ones; on real DEMs (tests/data,
README_dem.md) and real lidar (ahn_small.laz, autzen_trim.laz).
"""

from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
import rasterio
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import tinbuild
from tinbuild import _jit
from tinbuild.errors import InputError, ParameterError
from tinbuild.io.read.readers import read_points
from tinbuild.job import Job
from tinbuild.pipeline import run
from tinbuild.simplification import simplify

DATA = Path(__file__).resolve().parent / "data"
PYSHEDS = str(DATA / "pysheds_dem.tif")
GULLY = str(DATA / "west_bijou_gully.asc")
AHN = str(DATA / "ahn_small.laz")
AUTZEN = str(DATA / "autzen_trim.laz")


@pytest.fixture(scope="module")
def gully():
    return read_points(GULLY).xyz


@pytest.fixture(scope="module")
def pysheds():
    return read_points(PYSHEDS).xyz


def _orient(u, w, x, y):
    return (w[0] - u[0]) * (y - u[1]) - (w[1] - u[1]) * (x - u[0])


def exact_errors(tin, xyz) -> list:
    """|z - TIN(x, y)| of every point as a Fraction, in rational arithmetic, from a triangle
    that holds it (the largest over the triangles that do); fails if a point is in none."""
    p = tin.points
    tri = tin.triangles
    a, b, c = p[tri[:, 0]], p[tri[:, 1]], p[tri[:, 2]]
    out = []
    for i, (x, y, z) in enumerate(xyz):
        # candidates by floating point, widely; then decided exactly
        d = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
        l1 = ((b[:, 0] - x) * (c[:, 1] - y) - (b[:, 1] - y) * (c[:, 0] - x)) / d
        l2 = ((c[:, 0] - x) * (a[:, 1] - y) - (c[:, 1] - y) * (a[:, 0] - x)) / d
        near = np.flatnonzero((l1 >= -1e-6) & (l2 >= -1e-6) & (1 - l1 - l2 >= -1e-6))
        worst = None
        for t in near:
            v = [[Fraction(float(q)) for q in p[j]] for j in tri[t]]
            fx, fy, fz = Fraction(float(x)), Fraction(float(y)), Fraction(float(z))

            o = [_orient(v[0], v[1], fx, fy), _orient(v[1], v[2], fx, fy),
                 _orient(v[2], v[0], fx, fy)]  # fmt: skip
            if min(o) < 0:
                continue
            area = sum(o)
            plane = (o[1] * v[0][2] + o[2] * v[1][2] + o[0] * v[2][2]) / area
            err = abs(fz - plane)
            worst = err if worst is None else max(worst, err)
        assert worst is not None, f"point {i} is in no triangle"
        out.append(worst)
    return out


@pytest.mark.parametrize("tol", [0.25, 1.0])
def test_every_point_is_within_the_tolerance_exactly(gully, tol):
    s = simplify(gully, z_tolerance=tol)
    assert 3 < s.kept < len(gully) // 2 and s.stopped == "z_tolerance"
    exact = exact_errors(s.tin, gully)
    assert max(exact) <= Fraction(tol)
    errors = np.array([float(e) for e in exact])
    assert errors.max() <= tol and s.max_error <= tol
    assert errors.max() > 0.5 * tol  # it did not keep more than it needed near the worst
    assert s.rms_error == pytest.approx(float(np.sqrt(np.mean(errors**2))), rel=1e-9)
    assert s.rounds == 0
    s.tin.verify()


def test_the_tin_is_the_engines_tin_of_the_kept_points(pysheds):
    s = simplify(pysheds, z_tolerance=2.0)
    again = tinbuild.triangulate(s.tin.points)
    assert np.array_equal(np.sort(s.tin.triangles, axis=1)[np.lexsort(np.sort(
        s.tin.triangles, axis=1).T[::-1])], np.sort(again.triangles, axis=1)[np.lexsort(
        np.sort(again.triangles, axis=1).T[::-1])])  # fmt: skip
    z = s.tin.interpolate(pysheds[:, :2])
    assert np.nanmax(np.abs(z - pysheds[:, 2])) <= 2.0 + 1e-9
    assert not np.isnan(z).any()


def test_integer_dem_errors_of_exactly_the_tolerance_count_as_within(pysheds):
    # pysheds is int16: many points lie exactly 1 m from the TIN; they are proved within
    s = simplify(pysheds, z_tolerance=1.0)
    assert s.max_error == 1.0
    err = np.abs(s.tin.interpolate(pysheds[:, :2]) - pysheds[:, 2])
    assert np.count_nonzero(np.abs(err - 1.0) < 1e-9) > 100


def test_max_points_keeps_the_n_most_important_in_greedy_order(gully):
    small = simplify(gully, max_points=50)
    big = simplify(gully, max_points=120)
    assert (small.kept, big.kept) == (50, 120)
    assert small.stopped == big.stopped == "max_points"
    assert np.array_equal(big.order[:50], small.order)  # the greedy order is a ranking
    assert big.max_error < small.max_error
    assert set(small.order) == {int(i) for i in small.tin.input_index}


def test_both_stop_at_whichever_comes_first(tmp_path):
    job = Job(inputs=[GULLY], outputs=[str(tmp_path / "t.gpkg")], z_tolerance=0.01,
              max_points=60, crs="EPSG:26913")  # fmt: skip
    result = run(job)
    assert result.simplified.kept == 60 and result.simplified.stopped == "max_points"
    assert any("max-points" in w or "max_points" in w for w in result.warnings)
    loose = run(job.replace(z_tolerance=5.0, outputs=[str(tmp_path / "u.gpkg")]))
    assert loose.simplified.stopped == "z_tolerance" and loose.simplified.kept < 60


@pytest.mark.parametrize("path, classes, tol", [(AHN, (2,), 0.05), (AUTZEN, None, 2.0)])
def test_scattered_lidar_points(path, classes, tol, tmp_path):
    job = Job(inputs=[path], outputs=[str(tmp_path / "t.gpkg")], classes=classes,
              z_tolerance=tol)  # fmt: skip
    result = run(job)
    s = result.simplified
    assert s.mode == "strips" and 3 < s.kept < s.points_in // 2
    cloud = read_points(path, classes=list(classes) if classes else None)
    z = s.tin.interpolate(cloud.xyz[:, :2])
    assert not np.isnan(z).any()
    # duplicates merged by "first": the merged z is the first row's; others may differ
    tin_full = tinbuild.triangulate(cloud.xyz)
    kept_z = tin_full.points
    err = np.abs(s.tin.interpolate(kept_z[:, :2]) - kept_z[:, 2])
    assert err.max() <= tol * (1 + 1e-9) + 1e-9
    assert result.report["simplify"]["points_kept"] == s.kept


def _line(path, coords):
    import json

    path.write_text(json.dumps({"type": "FeatureCollection", "features": [{
        "type": "Feature", "properties": {},
        "geometry": {"type": "LineString", "coordinates": coords}}]}))  # fmt: skip
    return str(path)


def test_breaklines_and_clip_rings_are_kept_whole(gully, tmp_path):
    import json

    centre = gully[:, :2].mean(axis=0)
    near = np.argsort(np.hypot(*(gully[:, :2] - centre).T))
    vertices = (gully[near[[0, 60, 200]], :2] + [0.7, 0.3]).tolist()  # well inside the hull
    line = _line(tmp_path / "ridge.geojson", vertices)
    x0, y0 = gully[:, :2].min(axis=0) + 20
    x1, y1 = gully[:, :2].max(axis=0) - 20
    ring = [[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]]
    (tmp_path / "clip.geojson").write_text(json.dumps({"type": "FeatureCollection", "features": [{
        "type": "Feature", "properties": {},
        "geometry": {"type": "Polygon", "coordinates": [ring]}}]}))  # fmt: skip
    out = tmp_path / "t.gpkg"
    result = run(Job(inputs=[GULLY], outputs=[str(out)], breaklines=[line], z_tolerance=0.5,
                     clip=str(tmp_path / "clip.geojson")))  # fmt: skip
    s, tin = result.simplified, result.tin
    assert s.kept < s.points_in // 2
    constrained = tin.edge_table[tin.edge_constraint > 0, :2]
    hard = tin.edge_table[tin.edge_constraint == 1, :2]
    # the line's vertices are TIN vertices and hard edges join them along the line
    for vertex in vertices:
        assert np.any(np.all(tin.points[:, :2] == vertex, axis=1))
    seg_len = sum(np.hypot(*(np.subtract(vertices[i + 1], vertices[i]))) for i in range(2))
    hard_len = np.hypot(*(tin.points[hard[:, 0], :2] - tin.points[hard[:, 1], :2]).T).sum()
    assert hard_len == pytest.approx(seg_len, rel=1e-9)
    assert len(constrained) > len(hard)  # the clip ring's soft edges
    z = tin.interpolate(gully[:, :2])
    inside = ~np.isnan(z)
    assert inside.all()
    assert np.abs(z - gully[:, 2]).max() <= 0.5 + 1e-9
    assert result.report["simplify"]["check_rounds"] >= 0
    assert 0 < int(result.keep.sum()) < len(tin.triangles)  # the clip trimmed
    tin.verify()


def test_python_and_compiled_kernels_give_the_same_bits(gully):
    part = gully[:400]
    with _jit.python_kernels(True, chosen=True):
        py = simplify(part, z_tolerance=0.3)
    with _jit.python_kernels(False, chosen=True):
        nb = simplify(part, z_tolerance=0.3)
    assert np.array_equal(py.order, nb.order)
    assert (py.max_error, py.rms_error) == (nb.max_error, nb.rms_error)
    assert np.array_equal(py.tin.triangles, nb.tin.triangles)


@pytest.mark.parametrize("offset", [500_000.0, 1e10])
def test_offset_coordinates_keep_the_same_points(gully, offset):
    base = simplify(gully, z_tolerance=0.5)
    moved = gully.copy()
    moved[:, :2] += offset  # exact: the cell centres are multiples of 0.5 well inside 2**53
    assert np.array_equal(moved[:, :2] - offset, gully[:, :2])
    other = simplify(moved, z_tolerance=0.5)
    assert np.array_equal(base.order, other.order)
    assert other.max_error <= 0.5


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.lists(
        st.tuples(st.integers(0, 12), st.integers(0, 12), st.integers(-20, 20)),
        min_size=4,
        max_size=40,
        unique_by=lambda p: p[:2],
    ),
    st.sampled_from([0.5, 1.0, 3.0, 7.5]),
)
def test_property_small_integer_sets(pts, tol):
    xyz = np.array(pts, dtype=np.float64)
    xyz[:, 2] /= 4.0
    try:
        s = simplify(xyz, z_tolerance=tol)
    except tinbuild.DegenerateInputError:
        return  # all collinear
    assert max(exact_errors(s.tin, xyz)) <= Fraction(tol)
    hull = tinbuild.triangulate(xyz).hull_table[:, 1]
    full = tinbuild.triangulate(xyz).points
    corners = {tuple(full[i, :2]) for i in hull}
    assert {tuple(q) for q in s.tin.points[:, :2]} <= {tuple(q) for q in xyz[:, :2]}
    # the strict hull's corners are kept (collinear boundary points need not be)
    kept = {tuple(q) for q in s.tin.points[:, :2]}
    assert len(corners & kept) >= 3


def test_dem_to_simplified_tin_to_dem_stays_within_the_tolerance(tmp_path):
    out = tmp_path / "back.tif"
    run(Job(inputs=[PYSHEDS], outputs=[str(out)], like=PYSHEDS, z_tolerance=1.5))
    with rasterio.open(PYSHEDS) as src, rasterio.open(out) as back:
        a, b = src.read(1).astype(np.float64), back.read(1).astype(np.float64)
    assert (b != -9999).all()
    assert np.abs(a - b).max() <= 1.5 + 1e-4  # (float32 cells)


def test_report_of_the_command(tmp_path, cli):
    import json

    cli.run(GULLY, "-o", tmp_path / "t.gpkg", "--z-tolerance", "0.25", "--report",
            tmp_path / "r.json", "--crs", "EPSG:26913")  # fmt: skip
    rep = json.loads((tmp_path / "r.json").read_text())["simplify"]
    assert rep["points_in"] == 1088 and rep["points_kept"] < 1088
    assert rep["max_error"] <= 0.25 and 0 < rep["rms_error"] < rep["max_error"]
    assert rep["stopped"] == "z_tolerance" and rep["z_tolerance"] == 0.25


def test_duplicates_are_merged_before(gully):
    twice = np.concatenate([gully, gully + [0, 0, 1.0]])
    s = simplify(twice, z_tolerance=0.25, duplicates="max")
    assert s.points_in == len(gully) and s.duplicates_merged == len(gully)
    z = s.tin.interpolate(gully[:, :2])
    assert np.abs(z - (gully[:, 2] + 1.0)).max() <= 0.25 + 1e-9


@pytest.mark.parametrize("args, message", [
    (["--z-tolerance", "0"], "must be a positive"),
    (["--z-tolerance", "-1"], "must be a positive"),
    (["--z-tolerance", "nan"], "must be a positive"),
    (["--max-points", "2"], "2 is not in the range x>=3"),
    (["--max-points", "3"], "fewer than the"),
    (["--z-tolerance", "1", "--value", "z"], "cannot be combined with --value"),
    (["--max-points", "50", "--tile-size", "50", "-r", "5"], "does not work with tiles yet"),
])  # fmt: skip
def test_bad_options_are_one_line_and_write_nothing(args, message, tmp_path, cli):
    out = tmp_path / "t_{tile}.gpkg" if "--tile-size" in args else tmp_path / "t.gpkg"
    result = cli.run(GULLY, "--crs", "EPSG:26913", "-o", out, *args, code=None)
    assert result.exit_code in (1, 2), result.output
    assert message in result.output, result.output
    assert list(tmp_path.iterdir()) == []


def test_python_errors():
    with pytest.raises(ParameterError, match="z_tolerance"):
        Job(inputs=[GULLY], outputs=["t.gpkg"], z_tolerance=0)
    with pytest.raises(ParameterError, match="max_points"):
        Job(inputs=[GULLY], outputs=["t.gpkg"], max_points=2.5)
    with pytest.raises(InputError, match="needs z"):
        simplify(np.array([[0.0, 0], [1, 0], [0, 1]]), z_tolerance=1)
    with pytest.raises(ParameterError, match="give"):
        simplify(np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]))
