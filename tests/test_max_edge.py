"""--max-edge (every triangle with a long side, as PDAL / WhiteboxTools / LAStools -kill / lidR)
against --concavity (the peel from the outside, the old --max-edge), on real lidar with water:
tests/data/autzen_trim.laz (PDAL's Autzen sample; its ground returns include the sparse returns
of the Willamette river) and tests/data/ahn_small.laz (AHN, TU Delft: ground returns around a
building, which has none). See tests/data/README_readers.md for their sources."""

import json
import os

import fiona
import laspy
import numpy as np
import pytest
import rasterio
import shapely
from scipy import ndimage

import tinbuild
from conftest import float_side_lengths
from tinbuild import Job, run
from tinbuild.errors import ParameterError
from tinbuild.trim import auto_max_edge, concavity_mask, max_edge_mask

DATA = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data")
AUTZEN = os.path.join(DATA, "autzen_trim.laz")
AHN = os.path.join(DATA, "ahn_small.laz")
RIVER_L = 30.0  # feet (Oregon Lambert, international feet)


def max_edge_column(gpkg):
    """The max_edge attribute of every triangle written to the .gpkg."""
    import pyogrio

    _, _, _, (column,) = pyogrio.raw.read(
        gpkg, layer="triangles", columns=["max_edge"], read_geometry=False
    )
    return np.asarray(column, dtype=np.float64)


def ground(path):
    las = laspy.read(path)
    keep = np.asarray(las.classification) == 2
    return np.column_stack([las.x, las.y, las.z])[keep], las


@pytest.fixture(scope="module")
def river(tmp_path_factory):
    """The Autzen ground returns, as a DEM and a TIN, with --max-edge 30 and --concavity 30."""
    from cli_support import run_cli

    folder = tmp_path_factory.mktemp("river")
    out = {}
    for option in ("--max-edge", "--concavity"):
        name = option.strip("-")
        args = [AUTZEN, "--classes", "2", "-r", "3", option, RIVER_L, "-o", f"{name}.tif"]
        run_cli(*args, "-o", f"{name}.gpkg", "--report", f"{name}.json", cwd=folder)
        with rasterio.open(folder / f"{name}.tif") as src:
            out[name] = {"dem": src.read(1), "nodata": src.nodata, "transform": src.transform}
        out[name]["report"] = json.loads((folder / f"{name}.json").read_text())
        out[name]["gpkg"] = folder / f"{name}.gpkg"
    return out


def test_lidar_river_voids_are_nodata_with_max_edge_not_with_concavity(river):
    kill, peel = river["max-edge"], river["concavity"]
    assert kill["transform"] == peel["transform"] and kill["dem"].shape == peel["dem"].shape
    holes = kill["dem"] == kill["nodata"]
    outside = peel["dem"] == peel["nodata"]
    assert not (outside & ~holes).any()  # --max-edge removes at least what the peel does
    # the nodata regions of the --max-edge DEM that neither touch the border nor meet the
    # peeled outside are interior holes: the voids of the river
    labels, n = ndimage.label(holes)
    border = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    reached = np.unique(labels[outside])
    inner = np.setdiff1d(np.arange(1, n + 1), np.concatenate([border, reached]))
    in_holes = np.isin(labels, inner)
    assert len(inner) >= 5 and in_holes.sum() > 2000
    # --concavity interpolates across them: there its DEM has data, at the river's level
    # (the water surface is at about 406-412 ft, the ground beside the river at 418-434 ft)
    z = peel["dem"][in_holes]
    assert np.all(z != peel["nodata"])
    assert np.percentile(z, 90) < 413.0
    counts = kill["report"]["counts"]
    assert counts["trimmed_max_edge"] > peel["report"]["counts"]["trimmed_concavity"] > 0
    assert counts["trimmed_concavity"] == 0 and peel["report"]["counts"]["trimmed_max_edge"] == 0


def test_lidar_long_triangles_are_gone_from_the_gpkg(river):
    """Exactly the triangles of the TIN with a side longer than L are missing from the .gpkg."""
    xyz, _ = ground(AUTZEN)
    tin = tinbuild.triangulate(xyz)
    longest = float_side_lengths(tin.points, tin.triangles).max(axis=1)
    short = int((longest <= RIVER_L).sum())
    assert short < len(tin.triangles)
    kept = max_edge_column(river["max-edge"]["gpkg"])
    assert len(kept) == short == river["max-edge"]["report"]["counts"]["triangles_written"]
    assert kept.max() <= RIVER_L
    # with --concavity the triangles bridging the river's voids stay
    bridged = max_edge_column(river["concavity"]["gpkg"])
    assert (bridged > RIVER_L).sum() > 100
    assert len(bridged) - (bridged > RIVER_L).sum() == short  # the same short ones in both


def test_max_edge_auto_on_lidar_is_five_median_edges(tmp_path, cli):
    r = cli.run(AUTZEN, "--classes", "2", "--max-edge", "auto", "-o", "t.fgb", "-v",
                "--report", "-", cwd=tmp_path)  # fmt: skip
    report = json.loads(r.stdout)
    xyz, _ = ground(AUTZEN)
    tin = tinbuild.triangulate(xyz)
    expected = auto_max_edge(tin.points, tin.triangles)
    assert report["max_edge"] == {"value": expected, "auto": True}
    assert report["concavity"] is None and report["options"]["max_edge"] == "auto"
    assert f"--max-edge auto: {expected:g}" in r.stderr
    keep = max_edge_mask(tin.points, tin.triangles, expected)
    assert report["counts"]["triangles_written"] == int(keep.sum())


def test_building_void_is_a_hole_in_every_output(tmp_path):
    """AHN ground returns: the building in the middle has none. With --max-edge 3 its footprint
    is a hole in the TIN, the hull layer, the DEM, the LandXML surface, the mesh and the
    contours; with --concavity 3 it is bridged in all of them."""
    xyz, las = ground(AHN)
    roof = np.asarray(las.classification) == 6
    centre = np.array([np.mean(las.x[roof]), np.mean(las.y[roof])])
    assert np.hypot(*(xyz[:, :2] - centre).T).min() > 5.0  # no ground return near its centre
    found = {}
    for option in ("max_edge", "concavity"):
        folder = tmp_path / option
        folder.mkdir()
        outputs = [folder / n for n in ("t.gpkg", "d.tif", "s.xml", "m.ply")]
        result = run(Job(inputs=[AHN], classes=[2], outputs=outputs, res=0.5, contours=0.25,
                         **{option: 3.0}))  # fmt: skip
        kept = int(result.keep.sum())
        by_name = {os.path.basename(o["path"]): o for o in result.outputs}
        assert by_name["t.gpkg"]["features"]["triangles"] == kept
        assert by_name["s.xml"]["faces"] == kept
        with open(folder / "m.ply", "rb") as f:
            header = f.read(4000).split(b"end_header")[0].decode("ascii")
        assert f"element face {kept}" in header
        with fiona.open(folder / "t.gpkg", layer="hull") as src:
            hull = shapely.union_all([shapely.geometry.shape(f["geometry"]) for f in src])
        with fiona.open(folder / "t.gpkg", layer="contours") as src:
            lines = [shapely.geometry.shape(f["geometry"]) for f in src]
        with rasterio.open(folder / "d.tif") as src:
            row, col = src.index(*centre)
            cell = src.read(1)[row, col]
            nodata = src.nodata
        assert len(lines) > 10
        assert all(shapely.covers(shapely.buffer(hull, 1e-6), line) for line in lines)
        found[option] = (hull.contains(shapely.Point(centre)), cell == nodata, kept)
    assert found["max_edge"][:2] == (False, True)  # a hole: outside the hull, nodata
    assert found["concavity"][:2] == (True, False)  # bridged
    assert found["max_edge"][2] < found["concavity"][2]


def test_job_with_both_from_python(tmp_path):
    job = Job(inputs=[AUTZEN], classes=[2], outputs=[tmp_path / "d.tif"], res=10, max_edge=40,
              concavity="AUTO", report=tmp_path / "r.json")  # fmt: skip
    assert job.max_edge == 40.0 and job.concavity == "auto"
    result = run(job)
    tin, rep = result.tin, result.trim_report
    auto = auto_max_edge(tin.points, tin.triangles)
    assert rep.concavity == auto and rep.concavity_auto and rep.max_edge == 40.0
    peel = concavity_mask(tin.points, tin.triangles, tin.neighbors, auto)
    short = max_edge_mask(tin.points, tin.triangles, 40.0)
    np.testing.assert_array_equal(result.keep, peel & short)
    report = json.loads((tmp_path / "r.json").read_text())
    assert report == json.loads(json.dumps(result.report))
    assert report["report_version"] == 2
    assert report["options"]["max_edge"] == 40.0 and report["options"]["concavity"] == "auto"
    assert report["max_edge"] == {"value": 40.0, "auto": False}
    assert report["concavity"] == {"value": auto, "auto": True}
    counts = report["counts"]
    assert counts["trimmed_concavity"] == int((~peel).sum()) > 0
    assert counts["trimmed_max_edge"] == int((peel & ~short).sum()) > 0
    assert counts["trimmed_clip"] == 0
    removed = counts["trimmed_concavity"] + counts["trimmed_max_edge"] + counts["trimmed_clip"]
    assert counts["triangles"] - removed == counts["triangles_written"] == int(result.keep.sum())


@pytest.mark.parametrize("name", ["max_edge", "concavity"])
@pytest.mark.parametrize("bad", [0, -3.0, "long", float("nan")])
def test_job_refuses_a_bad_length(tmp_path, name, bad):
    with pytest.raises(ParameterError, match="positive|not a number|finite") as info:
        Job(inputs=[AUTZEN], outputs=[tmp_path / "t.gpkg"], **{name: bad})
    assert info.value.param == name
    assert os.listdir(tmp_path) == []
