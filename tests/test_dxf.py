"""DXF drawings (-o tin.dxf; tinbuild.io.write.dxf, written with ezdxf's R12 stream writer): read
back
by ezdxf and by GDAL's DXF driver (pyogrio in process, ogrinfo as a command), the triangles and
contours equal the run's, atomic writes (existing file, interruption, a full disk), degrees
refused, tiles equal to one run."""

import os
import shutil
import subprocess

import numpy as np
import pytest

import fs_support
import tinbuild
from tiles_support import boxes, files_of, fringe_points, written
from tinbuild import Job, run
from tinbuild.errors import CRSError, OutputError
from tinbuild.io.write.dxf import write_dxf

small_disk = fs_support.small_disk  # the fixture

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MEUSE = os.path.join(REPO, "sample_data", "meuse.csv")
AHN = os.path.join(REPO, "tests", "data", "ahn_small.laz")


def faces_of(path):
    """The 3DFACEs of a DXF (ezdxf): (layer, the four corners) each."""
    import ezdxf

    doc = ezdxf.readfile(path)
    return [(f.dxf.layer, [tuple(f.dxf.get(f"vtx{k}")) for k in range(4)])
            for f in doc.modelspace().query("3DFACE")]  # fmt: skip


def polylines_of(path):
    import ezdxf

    doc = ezdxf.readfile(path)
    return [(p.dxf.layer, p.is_3d_polyline, p.is_closed, [tuple(v) for v in p.points()])
            for p in doc.modelspace().query("POLYLINE")]  # fmt: skip


def rounded(corners):
    return tuple(sorted(tuple(round(c, 6) for c in v) for v in corners))


@pytest.fixture(scope="module")
def meuse_dxf(tmp_path_factory):
    folder = tmp_path_factory.mktemp("dxf")
    result = run(Job(inputs=[MEUSE], outputs=[folder / "tin.dxf"], contours=0.5,
                     concavity="auto"))  # fmt: skip
    return folder / "tin.dxf", result


def test_a_3dface_per_kept_triangle_on_layer_tin(meuse_dxf):
    path, result = meuse_dxf
    faces = faces_of(path)
    kept = result.tin.triangles[result.keep]
    assert len(faces) == len(kept) == result.outputs[0]["faces"] and not result.keep.all()
    assert {layer for layer, _ in faces} == {"TIN"}
    for _, corners in faces:
        assert corners[3] == corners[2]  # a triangle: the fourth corner repeats the third
    want = sorted(rounded(result.tin.points[t]) for t in kept)
    assert sorted(rounded(c[:3]) for _, c in faces) == want
    for _, c in faces:  # counter-clockwise seen from above
        (ax, ay, _), (bx, by, _), (cx, cy, _) = c[:3]
        assert (bx - ax) * (cy - ay) - (by - ay) * (cx - ax) > 0


def test_contours_are_3d_polylines_on_their_own_layer(meuse_dxf):
    path, result = meuse_dxf
    lines = polylines_of(path)
    c = result.contours
    assert len(lines) == len(c) > 5 and result.outputs[0]["contours"] == len(c)
    assert {layer for layer, *_ in lines} == {"CONTOURS"}
    assert all(is_3d for _, is_3d, _, _ in lines)
    for i, (_, _, closed, pts) in enumerate(lines):
        xyz = c.coords(i)
        assert closed == bool(c.closed[i])
        expected = xyz[:-1] if closed else xyz
        np.testing.assert_allclose(np.array(pts), expected, rtol=0, atol=1e-6)


# GDAL 3.6 warns of an unclosed ring on every triangle 3DFACE (its fourth corner repeats the
# third, as the DXF reference says for a triangle); it then reads the closed triangle
@pytest.mark.filterwarnings("ignore:Non closed ring detected")
def test_gdal_reads_it(meuse_dxf):
    """GDAL's DXF driver: every face as a polygon with z, every contour as a line with z."""
    import pyogrio

    path, result = meuse_dxf
    table = pyogrio.raw.read(path)
    meta, _, wkb, fields = table
    import shapely

    geoms = shapely.from_wkb(wkb)
    layers = fields[list(meta["fields"]).index("Layer")]
    tin = geoms[layers == "TIN"]
    lines = geoms[layers == "CONTOURS"]
    assert len(tin) == int(result.keep.sum()) and len(lines) == len(result.contours)
    assert set(shapely.get_type_id(tin)) == {3} and shapely.has_z(tin).all()  # polygons
    assert set(shapely.get_type_id(lines)) <= {1, 2} and shapely.has_z(lines).all()
    area = shapely.area(tin).sum()
    p = result.tin.points[result.tin.triangles[result.keep]]
    ab, ac = p[:, 1, :2] - p[:, 0, :2], p[:, 2, :2] - p[:, 0, :2]
    expected = 0.5 * np.abs(ab[:, 0] * ac[:, 1] - ab[:, 1] * ac[:, 0]).sum()
    assert area == pytest.approx(expected, rel=1e-9)
    if shutil.which("ogrinfo"):
        out = subprocess.run(["ogrinfo", "-ro", "-so", "-al", str(path)], capture_output=True,
                             text=True, timeout=120)  # fmt: skip
        assert out.returncode == 0 and "using driver `DXF' successful" in out.stdout
        count = int(out.stdout.split("Feature Count: ")[1].split()[0])
        assert count == len(tin) + len(lines)


def test_lidar_to_dxf_by_the_command(tmp_path, cli):
    cli.run(AHN, "--classes", "2", "-o", "tin.dxf", "-o", "tin.gpkg", "--contours", "0.25",
            "--report", "r.json", cwd=tmp_path)  # fmt: skip
    import json

    rep = json.loads((tmp_path / "r.json").read_text())
    (dxf,) = [o for o in rep["outputs"] if o["kind"] == "dxf"]
    assert dxf["driver"] == "DXF" and dxf["layers"] == ["TIN", "CONTOURS"]
    assert dxf["faces"] == rep["counts"]["triangles_written"] > 30_000
    assert len(faces_of(tmp_path / "tin.dxf")) == dxf["faces"]


# --- atomic, refused ---------------------------------------------------------------------------


def test_existing_refused_and_an_interrupted_write_keeps_the_old_file(tmp_path):
    tin = tinbuild.triangulate(np.random.default_rng(4).random((70_000, 3)) * [1e3, 1e3, 50])
    path = tmp_path / "big.dxf"
    path.write_bytes(b"old")
    with pytest.raises(OutputError, match="exists; use --overwrite to replace it"):
        write_dxf(path, tin)

    def progress(done, total):
        if done < total:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_dxf(path, tin, overwrite=True, progress=progress)
    assert sorted(os.listdir(tmp_path)) == ["big.dxf"] and path.read_bytes() == b"old"


@pytest.mark.parametrize("overwrite", [False, True])
def test_a_full_disk_is_one_line_and_keeps_the_old_drawing(small_disk, overwrite):
    tin = tinbuild.triangulate(np.random.default_rng(1).random((20_000, 3)) * [1e3, 1e3, 50])
    out = small_disk / "t.dxf"
    if overwrite:
        out.write_bytes(b"the old drawing")
    with pytest.raises(OutputError) as info:
        write_dxf(out, tin, overwrite=overwrite)
    assert str(info.value) == f"no space left on device writing {out}"
    assert os.listdir(small_disk) == (["t.dxf"] if overwrite else [])
    if overwrite:
        assert out.read_bytes() == b"the old drawing"


def test_degrees_and_no_z_are_refused_before_anything_is_written(tmp_path, cli):
    lonlat = np.random.default_rng(2).random((50, 3)) * [0.01, 0.01, 10] + [5, 52, 0]
    with pytest.raises(CRSError, match="a DXF drawing needs projected coordinates"):
        run(Job(points=lonlat, crs="EPSG:4326", outputs=[tmp_path / "a.tif", tmp_path / "a.dxf"],
                res=0.001))  # fmt: skip
    assert os.listdir(tmp_path) == []
    with pytest.raises(OutputError, match="needs elevations"):
        write_dxf(tmp_path / "b.dxf", tinbuild.triangulate(lonlat[:, :2]))
    r = cli.run(MEUSE, "-o", "x.dxf", "-f", "DXF", "--contours", "1", cwd=tmp_path)
    assert r.exit_code == 0 and os.path.exists(tmp_path / "x.dxf")
    r = cli.run(MEUSE, "-o", "y.dxf", "--contours", "0", cwd=tmp_path, code=2)
    assert not os.path.exists(tmp_path / "y.dxf")


# --- tiles -------------------------------------------------------------------------------------


def test_dxf_tiles_hold_the_one_runs_faces_each_once(tmp_path):
    """The tiles' drawings together: the 3DFACEs of one run over the whole collection, each
    written by exactly one tile (the tile owning the triangle)."""
    from tinbuild.collection import plan_tiles, run_tiles

    xyz = fringe_points(np.random.default_rng(6), 200, 100, 900)
    inputs = files_of(xyz, tmp_path, boxes([0, 100, 200], [0, 100]))
    (tmp_path / "tiles").mkdir()
    job = Job(inputs=inputs, outputs=[tmp_path / "tiles" / "t_{tile}.dxf"])
    batch = run_tiles(plan_tiles(job, tile_size=50))
    assert batch.named("failed") == [] and batch.uncertified == []
    run(Job(inputs=inputs, outputs=[tmp_path / "one.dxf"]))
    tiles = [rounded(c[:3]) for p in written(tmp_path / "tiles" / "t_*.dxf")
             for _, c in faces_of(p)]  # fmt: skip
    one = [rounded(c[:3]) for _, c in faces_of(tmp_path / "one.dxf")]
    assert len(tiles) == len(set(tiles)) == len(one) > 1500 and set(tiles) == set(one)
