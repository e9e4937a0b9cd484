"""Mesh exports (PLY, OBJ, 2DM) read back by parsers written here and compared with the Tin:
coordinates bit for bit, faces equal and CCW, trimming, CRS carriers, atomic writes; and the
exact number formatting (tinbuild.io.write.numtext) they rely on."""

import json
import os

import numpy as np
import pytest

import tinbuild
from tinbuild import Job, run
from tinbuild.errors import OutputError
from tinbuild.io.write.mesh import write_mesh
from tinbuild.io.write.numtext import RowFormat, format_rows, shortest_decimals

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MEUSE = os.path.join(REPO, "sample_data", "meuse.csv")


def synthetic_points(n=300, seed=5):
    rng = np.random.default_rng(seed)
    x = rng.uniform(500_000.0, 501_000.0, n)
    y = rng.uniform(6_000_000.0, 6_002_000.0, n)
    z = rng.uniform(-5.0, 300.0, n)
    z[:10] = np.round(z[:10], 2)
    return np.column_stack([x, y, z])


@pytest.fixture(scope="module")
def tin():
    return tinbuild.triangulate(synthetic_points())


def bits(a):
    return np.ascontiguousarray(a, dtype=np.float64).view(np.int64)


def orient(xy, faces):
    a, b, c = xy[faces[:, 0]], xy[faces[:, 1]], xy[faces[:, 2]]
    return (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])


# --- parsers ---------------------------------------------------------------------------------


def read_ply(path):
    data = open(path, "rb").read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode("ascii").splitlines()
    assert header[0] == "ply" and header[1] == "format binary_little_endian 1.0"
    n_v = n_f = None
    props = []
    for line in header:
        words = line.split()
        if words[:2] == ["element", "vertex"]:
            n_v = int(words[2])
        elif words[:2] == ["element", "face"]:
            n_f = int(words[2])
        elif words[0] == "property":
            props.append(" ".join(words[1:]))
    assert props == [
        "double x",
        "double y",
        "double z",
        "list uchar int vertex_indices",
    ]
    vdt = np.dtype([("x", "<f8"), ("y", "<f8"), ("z", "<f8")])
    fdt = np.dtype([("n", "u1"), ("v", "<i4", (3,))])
    assert len(data) == end + n_v * vdt.itemsize + n_f * fdt.itemsize
    v = np.frombuffer(data, dtype=vdt, count=n_v, offset=end)
    f = np.frombuffer(data, dtype=fdt, count=n_f, offset=end + n_v * vdt.itemsize)
    assert (f["n"] == 3).all()
    comments = [line[8:] for line in header if line.startswith("comment ")]
    return np.column_stack([v["x"], v["y"], v["z"]]), f["v"].astype(np.int64), comments


def read_obj(path):
    pts, faces, comments = [], [], []
    for line in open(path, encoding="ascii"):
        words = line.split()
        if not words:
            continue
        if words[0] == "v":
            pts.append([float(w) for w in words[1:]])
        elif words[0] == "f":
            faces.append([int(w) - 1 for w in words[1:]])
        elif words[0] == "#":
            comments.append(line[2:].rstrip("\n"))
    return np.array(pts).reshape(-1, 3), np.array(faces, dtype=np.int64).reshape(-1, 3), comments


def read_2dm(path):
    lines = open(path, encoding="ascii").read().splitlines()
    assert lines[0] == "MESH2D"  # MDAL (QGIS) refuses a 2dm whose first line is not MESH2D
    nodes, elems = {}, {}
    for line in lines[1:]:
        words = line.split(" ")  # MDAL splits on single spaces
        if words[0] == "ND":
            nodes[int(words[1])] = [float(w) for w in words[2:5]]
            assert len(words) == 5
        elif words[0] == "E3T":
            assert len(words) == 6 and words[5] == "1"
            elems[int(words[1])] = [int(w) for w in words[2:5]]
    assert sorted(nodes) == list(range(1, len(nodes) + 1))
    assert sorted(elems) == list(range(1, len(elems) + 1))
    pts = np.array([nodes[i] for i in range(1, len(nodes) + 1)])
    faces = np.array([elems[i] for i in range(1, len(elems) + 1)], dtype=np.int64) - 1
    return pts, faces, lines


READERS = {"ply": read_ply, "obj": read_obj, "2dm": read_2dm}


# --- the formats -----------------------------------------------------------------------------


@pytest.mark.parametrize("ext", ["ply", "obj", "2dm"])
def test_points_and_faces_equal_the_tins(tmp_path, tin, ext):
    path = tmp_path / f"mesh.{ext}"
    info = write_mesh(path, tin, crs="EPSG:25832")
    pts, faces, _ = READERS[ext](path)
    assert info["driver"] == {"ply": "PLY", "obj": "OBJ", "2dm": "2DM"}[ext]
    assert info["points"] == len(tin.points) and info["faces"] == len(tin.triangles)
    assert info["bytes"] == os.path.getsize(path)
    np.testing.assert_array_equal(bits(pts), bits(tin.points))
    np.testing.assert_array_equal(faces, tin.triangles)
    assert (orient(pts[:, :2], faces) > 0).all()
    assert (pts[:, 1] >= 6_000_000).all()  # x and y in their own columns


@pytest.mark.parametrize("ext", ["ply", "obj", "2dm"])
def test_trimmed_tin_drops_unused_points_and_renumbers(tmp_path, tin, ext):
    centroid_y = tin.points[tin.triangles, 1].mean(axis=1)
    keep = centroid_y > np.quantile(centroid_y, 0.7)
    path = tmp_path / f"top.{ext}"
    info = write_mesh(path, tin, keep=keep)
    pts, faces, _ = READERS[ext](path)
    used = np.unique(tin.triangles[keep])
    assert len(used) < len(tin.points)
    assert info["points"] == len(pts) == len(used)
    np.testing.assert_array_equal(bits(pts), bits(tin.points[used]))
    np.testing.assert_array_equal(used[faces], tin.triangles[keep])
    assert faces.min() == 0 and faces.max() == len(used) - 1
    assert (orient(pts[:, :2], faces) > 0).all()


def test_ply_and_obj_carry_the_crs_in_comments(tmp_path, tin):
    write_mesh(tmp_path / "a.ply", tin, crs="EPSG:2263")
    write_mesh(tmp_path / "a.obj", tin, crs="EPSG:2263")
    for comments in (read_ply(tmp_path / "a.ply")[2], read_obj(tmp_path / "a.obj")[2]):
        assert "crs EPSG:2263" in comments
        wkt = [c for c in comments if c.startswith("crs_wkt ")]
        assert len(wkt) == 1 and "Long Island" in wkt[0]
    write_mesh(tmp_path / "b.ply", tin)
    assert not any(c.startswith("crs") for c in read_ply(tmp_path / "b.ply")[2])


def test_2dm_crs_goes_to_a_prj_sidecar(tmp_path, tin):
    import pyproj

    write_mesh(tmp_path / "m.2dm", tin, crs="EPSG:25832")
    prj = (tmp_path / "m.prj").read_text()
    assert prj.startswith("PROJCS[")
    assert pyproj.CRS(prj).to_epsg() == 25832
    _, _, lines = read_2dm(tmp_path / "m.2dm")
    assert lines[1] == 'MESHNAME "m"' and lines[2] == "NUM_MATERIALS_PER_ELEM 1"
    # replaced without a CRS: the old .prj would now be a lie, so it goes
    write_mesh(tmp_path / "m.2dm", tin, overwrite=True)
    assert sorted(os.listdir(tmp_path)) == ["m.2dm"]


def test_2dm_prj_sidecar_is_not_clobbered(tmp_path, tin):
    (tmp_path / "m.prj").write_text("precious")
    with pytest.raises(OutputError, match=r"m\.prj exists; use --overwrite"):
        write_mesh(tmp_path / "m.2dm", tin, crs="EPSG:25832")
    assert sorted(os.listdir(tmp_path)) == ["m.prj"]


@pytest.mark.parametrize("ext", ["ply", "obj", "2dm"])
def test_existing_mesh_refused_and_interrupt_leaves_the_old_file(tmp_path, ext):
    tin = tinbuild.triangulate(synthetic_points(n=70_000, seed=11))
    path = tmp_path / f"big.{ext}"
    path.write_bytes(b"old")
    with pytest.raises(OutputError, match="exists; use --overwrite to replace it"):
        write_mesh(path, tin)

    def progress(done, total):
        if done < total:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_mesh(path, tin, overwrite=True, progress=progress)
    assert sorted(os.listdir(tmp_path)) == [f"big.{ext}"]
    assert path.read_bytes() == b"old"


def test_tin_without_z_and_bad_names_are_refused(tmp_path):
    tin2d = tinbuild.triangulate(synthetic_points()[:, :2])
    with pytest.raises(OutputError, match="needs elevations"):
        write_mesh(tmp_path / "flat.ply", tin2d)
    tin = tinbuild.triangulate(synthetic_points(n=20))
    with pytest.raises(OutputError, match=r"supported extensions: \.ply \.obj \.2dm"):
        write_mesh(tmp_path / "mesh.stl", tin)
    with pytest.raises(OutputError, match="unknown mesh format 'STL'"):
        write_mesh(tmp_path / "mesh.ply", tin, fmt="STL")
    with pytest.raises(OutputError, match="every triangle was trimmed"):
        write_mesh(tmp_path / "mesh.ply", tin, keep=np.zeros(len(tin.triangles), dtype=bool))
    assert os.listdir(tmp_path) == []


# --- exact numbers ---------------------------------------------------------------------------


def test_shortest_decimals_read_back_exactly_with_repr_digits():
    rng = np.random.default_rng(1)
    values = np.concatenate(
        [
            rng.uniform(500_000, 510_000, 20_000),
            rng.uniform(5.6e6, 5.61e6, 20_000),
            np.round(rng.uniform(-100, 1000, 20_000), 3),
            rng.standard_normal(20_000) * 10.0 ** rng.integers(-4, 16, 20_000),
            2.0 ** rng.integers(-13, 53, 2_000).astype(float),
            np.nextafter(2.0 ** rng.integers(-13, 53, 2_000).astype(float), 0),
            [0.0, -0.0, 0.1, 0.3, 1e-4, 1.5, 9_007_199_254_740_993.0, 9.999999999999998e15],
            # outside the positional range: repr's own text
            [1e-5, -3.2e-7, 1e16, 2.5e300, 5e-324, np.nextafter(1e-4, 0)],
        ]
    )
    text = bytes(format_rows(RowFormat(["f", "\n"]), floats=values[:, None])).decode()
    lines = text.split("\n")[:-1]
    back = np.array([float(s) for s in lines])
    np.testing.assert_array_equal(bits(back), bits(values))
    for s, v in zip(lines, values, strict=True):
        r = repr(float(v))
        assert s == (r[:-2] if r.endswith(".0") else r), (s, r)
    _, dec = shortest_decimals(values)
    a = np.abs(values)
    positional = (a == 0) | ((a >= 1e-4) & (a < 1e16))
    assert (dec[-6:] == -1).all() and positional[:-6].mean() > 0.9
    np.testing.assert_array_equal(dec >= 0, positional)


def test_row_format_mixes_ints_floats_and_literals():
    fmt = RowFormat(['<P id="', "i", '">', "f", " ", "f", "</P>\n"])
    out = format_rows(fmt, np.array([[1], [-20]]), np.array([[0.5, -3.0], [1e-5, 1234.5678]]))
    assert bytes(out) == b'<P id="1">0.5 -3</P>\n<P id="-20">1e-05 1234.5678</P>\n'


# --- the command -----------------------------------------------------------------------------


def test_run_meshes_trimmed_like_the_tin(tmp_path):
    outputs = [tmp_path / f"m.{ext}" for ext in ("ply", "obj", "2dm", "gpkg")]
    result = run(Job(inputs=[MEUSE], outputs=outputs, concavity="auto", report=tmp_path / "r.json"))
    report = json.loads((tmp_path / "r.json").read_text())
    by_path = {os.path.basename(o["path"]): o for o in report["outputs"]}
    written = report["counts"]["triangles_written"]
    assert report["counts"]["trimmed_concavity"] > 0
    assert written == int(result.keep.sum())
    kept = result.tin.triangles[result.keep]
    for ext in ("ply", "obj", "2dm"):
        pts, faces, _ = READERS[ext](tmp_path / f"m.{ext}")
        assert by_path[f"m.{ext}"]["kind"] == "mesh"
        assert by_path[f"m.{ext}"]["faces"] == len(faces) == written
        assert (orient(pts[:, :2], faces) > 0).all()
        # meuse's elev column, read back exactly: 3 decimals, from 5.18 to 10.52
        assert pts[:, 2].min() >= 5.18 and pts[:, 2].max() <= 10.52
        # the faces are the kept triangles of the Result's Tin, bit for bit
        assert np.array_equal(
            bits(np.sort(pts[faces].reshape(-1, 3), axis=0)),
            bits(np.sort(result.tin.points[kept].reshape(-1, 3), axis=0)),
        )
    assert by_path["m.2dm"]["files"] == [str(tmp_path / "m.2dm"), str(tmp_path / "m.prj")]


def test_cli_existing_2dm_sidecar_refused_and_driver_names(tmp_path, cli):
    (tmp_path / "m.prj").write_text("precious")
    result = cli.run(MEUSE, "-o", "m.2dm", cwd=tmp_path, code=1)
    assert result.output.strip() == "Error: m.prj already exists; use --overwrite to replace it"
    assert sorted(os.listdir(tmp_path)) == ["m.prj"]
    result = cli.run(MEUSE, "-o", "mesh.dat", "-f", "ply", cwd=tmp_path)
    assert len(read_ply(tmp_path / "mesh.dat")[1]) > 0
    result = cli.run(MEUSE, "-o", "mesh.stl", cwd=tmp_path, code=2)
    assert ".2dm" in result.output and ".ply" in result.output
    result = cli.run(MEUSE, "-o", "mesh.stl", "-f", "STL", cwd=tmp_path, code=2)
    assert "2DM" in result.output and "LandXML" in result.output


def test_output_kind_of_the_exports():
    from tinbuild.errors import ParameterError
    from tinbuild.formats import output_kind

    assert output_kind("a.XML", None) == ("landxml", "LandXML")
    assert output_kind("a.landxml", None) == ("landxml", "LandXML")
    assert output_kind("a.ply", None) == ("mesh", "PLY")
    assert output_kind("a.obj", None) == ("mesh", "OBJ")
    assert output_kind("a.2DM", None) == ("mesh", "2DM")
    assert output_kind("a.dat", "2dm") == ("mesh", "2DM")
    assert output_kind("a.dat", "landxml") == ("landxml", "LandXML")
    with pytest.raises(ParameterError, match="known drivers: .*OBJ.*PLY") as err:
        output_kind("a.dat", "stl")
    assert err.value.param == "driver"
