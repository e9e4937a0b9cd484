"""LandXML 1.2 export: written, parsed back with the standard library, compared with the Tin.

Coordinates must come back bit for bit, in the northing easting elevation order (the test data's
x and y ranges do not overlap, so a swap cannot go unseen), faces CCW seen from above, only the
points of the kept triangles, renumbered 1..n; units from the CRS; atomic, no clobbering.
"""

import json
import os
import warnings
import xml.etree.ElementTree as ET

import numpy as np
import pytest

import tinbuild
from tinbuild import Job, run
from tinbuild.errors import CRSError, OutputError
from tinbuild.io.write.landxml import NAMESPACE, write_landxml

NS = "{" + NAMESPACE + "}"
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MEUSE = os.path.join(REPO, "sample_data", "meuse.csv")


def synthetic_points(n=300, seed=3):
    """x in 500000..501000, y in 6000000..6002000: the two ranges cannot be confused."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(500_000.0, 501_000.0, n)
    y = rng.uniform(6_000_000.0, 6_002_000.0, n)
    z = rng.uniform(-5.0, 300.0, n)
    z[:10] = np.round(z[:10], 2)  # a few short decimals among the 17-digit ones
    return np.column_stack([x, y, z])


@pytest.fixture(scope="module")
def tin():
    return tinbuild.triangulate(synthetic_points())


def parse(path):
    """Root attributes, Units child, CoordinateSystem attributes, points (id order), faces."""
    ids, pts, faces = [], [], []
    root = units = coord = app = definition = surface = None
    for event, elem in ET.iterparse(path, events=("start", "end")):
        if event == "start":
            if root is None:
                root = elem
            continue
        tag = elem.tag
        if tag == NS + "P":
            ids.append(int(elem.get("id")))
            pts.append([float(v) for v in elem.text.split()])
            elem.clear()
        elif tag == NS + "F":
            faces.append([int(v) for v in elem.text.split()])
            elem.clear()
        elif tag == NS + "Units":
            units = list(elem)[0]
        elif tag == NS + "CoordinateSystem":
            coord = dict(elem.attrib)
        elif tag == NS + "Application":
            app = dict(elem.attrib)
        elif tag == NS + "Definition":
            definition = dict(elem.attrib)
        elif tag == NS + "Surface":
            surface = dict(elem.attrib)
    return {
        "root": root,
        "units": units,
        "coord": coord,
        "app": app,
        "definition": definition,
        "surface": surface,
        "ids": np.array(ids),
        "nez": np.array(pts, dtype=np.float64).reshape(-1, 3),
        "faces": np.array(faces, dtype=np.int64).reshape(-1, 3),
    }


def orient(xy, faces):
    a, b, c = xy[faces[:, 0]], xy[faces[:, 1]], xy[faces[:, 2]]
    return (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])


def bits(a):
    return np.ascontiguousarray(a, dtype=np.float64).view(np.int64)


def test_points_and_faces_equal_the_tins(tmp_path, tin):
    path = tmp_path / "surface.xml"
    info = write_landxml(path, tin, crs="EPSG:25832")
    doc = parse(path)
    assert info["points"] == len(tin.points) and info["faces"] == len(tin.triangles)
    assert doc["ids"].tolist() == list(range(1, len(tin.points) + 1))
    # northing easting elevation: the first value is y, the second x
    assert (doc["nez"][:, 0] >= 6_000_000.0).all() and (doc["nez"][:, 1] < 501_000.0).all()
    xyz = doc["nez"][:, [1, 0, 2]]
    np.testing.assert_array_equal(bits(xyz), bits(tin.points))
    np.testing.assert_array_equal(doc["faces"] - 1, tin.triangles)
    assert (orient(xyz[:, :2], doc["faces"] - 1) > 0).all()
    assert doc["definition"]["surfType"] == "TIN"
    assert float(doc["definition"]["elevMin"]) == tin.points[:, 2].min()
    assert float(doc["definition"]["elevMax"]) == tin.points[:, 2].max()
    assert doc["surface"]["name"] == "surface"


def test_header_namespace_version_application(tmp_path, tin):
    path = tmp_path / "s.landxml"
    write_landxml(path, tin, crs="EPSG:25832", name='Site "A" & <B>')
    doc = parse(path)
    root = doc["root"]
    assert root.tag == NS + "LandXML"
    assert root.get("version") == "1.2"
    assert len(root.get("date")) == 10 and root.get("date")[4] == "-"
    assert len(root.get("time")) == 8 and root.get("time")[2] == ":"
    assert doc["app"]["name"] == "tinbuild"
    assert doc["app"]["version"] == tinbuild.__version__
    assert doc["surface"]["name"] == 'Site "A" & <B>'  # escaped, read back intact


def test_trimmed_tin_writes_only_used_points_renumbered(tmp_path, tin):
    centroid_x = tin.points[tin.triangles, 0].mean(axis=1)
    keep = centroid_x < np.median(centroid_x)
    path = tmp_path / "half.xml"
    info = write_landxml(path, tin, keep=keep, crs="EPSG:25832")
    doc = parse(path)
    used = np.unique(tin.triangles[keep])
    assert len(used) < len(tin.points)
    assert info["points"] == len(used) and info["faces"] == int(keep.sum())
    assert doc["ids"].tolist() == list(range(1, len(used) + 1))
    xyz = doc["nez"][:, [1, 0, 2]]
    np.testing.assert_array_equal(bits(xyz), bits(tin.points[used]))
    # the faces, mapped back to the Tin's point ids, are the kept triangles in order
    np.testing.assert_array_equal(used[doc["faces"] - 1], tin.triangles[keep])
    assert (orient(xyz[:, :2], doc["faces"] - 1) > 0).all()


@pytest.mark.parametrize(
    "crs, system, linear, epsg",
    [
        ("EPSG:25832", "Metric", "meter", "25832"),
        ("EPSG:32633", "Metric", "meter", "32633"),
        ("EPSG:2263", "Imperial", "USSurveyFoot", "2263"),  # NAD83 / New York Long Island (ftUS)
        ("EPSG:2222", "Imperial", "foot", "2222"),  # NAD83 / Arizona East (ft): international
        ("EPSG:25832+5783", "Metric", "meter", "5555"),  # compound: UTM 32N + DHHN92 height
    ],
)
def test_units_and_coordinate_system_from_the_crs(tmp_path, tin, crs, system, linear, epsg):
    path = tmp_path / "u.xml"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a CRS with a known unit gives no warning
        info = write_landxml(path, tin, crs=crs)
    doc = parse(path)
    assert doc["units"].tag == NS + system
    assert doc["units"].get("linearUnit") == linear
    assert doc["units"].get("areaUnit") in ("squareMeter", "squareFoot")
    assert doc["coord"]["epsgCode"] == epsg
    assert doc["coord"]["ogcWktCode"].startswith(("PROJCS[", "COMPD_CS["))
    assert info["units"] == linear and str(info["epsg"]) == epsg


def test_no_crs_is_metres_with_a_warning(tmp_path, tin):
    path = tmp_path / "nocrs.xml"
    with pytest.warns(UserWarning, match="no CRS.*metres"):
        write_landxml(path, tin)
    doc = parse(path)
    assert doc["units"].tag == NS + "Metric" and doc["units"].get("linearUnit") == "meter"
    assert doc["coord"] is None


def test_geographic_crs_is_refused_and_nothing_written(tmp_path, tin):
    path = tmp_path / "geo.xml"
    with pytest.raises(CRSError, match="projected coordinates.*reproject with to_crs"):
        write_landxml(path, tin, crs="EPSG:4326")
    assert os.listdir(tmp_path) == []


def test_tin_without_z_is_refused(tmp_path):
    tin2d = tinbuild.triangulate(synthetic_points()[:, :2])
    with pytest.raises(OutputError, match="needs elevations"):
        write_landxml(tmp_path / "flat.xml", tin2d, crs="EPSG:25832")
    assert os.listdir(tmp_path) == []


def test_existing_file_refused_without_overwrite(tmp_path, tin):
    path = tmp_path / "s.xml"
    path.write_bytes(b"precious")
    with pytest.raises(OutputError, match="exists; use --overwrite to replace it"):
        write_landxml(path, tin, crs="EPSG:25832")
    assert path.read_bytes() == b"precious"
    write_landxml(path, tin, crs="EPSG:25832", overwrite=True)
    assert len(parse(path)["ids"]) == len(tin.points)
    assert sorted(os.listdir(tmp_path)) == ["s.xml"]


def test_interrupted_write_leaves_nothing(tmp_path):
    # more points than one block of rows, so that the progress callback runs mid-file
    tin = tinbuild.triangulate(synthetic_points(n=70_000, seed=9))
    calls = []

    def progress(done, total):
        calls.append(done)
        if len(calls) == 2:
            raise KeyboardInterrupt

    path = tmp_path / "big.xml"
    path.write_bytes(b"old")
    with pytest.raises(KeyboardInterrupt):
        write_landxml(path, tin, crs="EPSG:25832", overwrite=True, progress=progress)
    assert sorted(os.listdir(tmp_path)) == ["big.xml"]
    assert path.read_bytes() == b"old"


def test_streamed_in_blocks_and_matches_a_single_block(tmp_path, monkeypatch):
    """Block boundaries do not change the text: the file equals the one written in one block."""
    import tinbuild.io.write.mesh as mesh

    tin = tinbuild.triangulate(synthetic_points(n=500, seed=4))
    a, b = tmp_path / "a.xml", tmp_path / "b.xml"
    calls = []
    monkeypatch.setattr(mesh, "BLOCK_ROWS", 100)
    write_landxml(a, tin, crs="EPSG:25832", name="s", progress=lambda d, t: calls.append(d))
    monkeypatch.setattr(mesh, "BLOCK_ROWS", 10**9)
    write_landxml(b, tin, crs="EPSG:25832", name="s")
    assert len(calls) > 10 and calls[-1] == len(tin.points) + len(tin.triangles)

    def strip(p):
        return [ln for ln in p.read_text().splitlines() if "date=" not in ln and "time" not in ln]

    assert strip(a) == strip(b)


# --- the command ------------------------------------------------------------------------------


def test_run_landxml_with_other_outputs_trimmed_and_reported(tmp_path):
    result = run(
        Job(
            inputs=[MEUSE],
            outputs=[tmp_path / "m.xml", tmp_path / "m.ply", tmp_path / "m.gpkg"],
            concavity="auto",
            report=tmp_path / "r.json",
        )
    )
    report = json.loads((tmp_path / "r.json").read_text())
    by_path = {os.path.basename(o["path"]): o for o in report["outputs"]}
    assert by_path["m.xml"]["kind"] == "landxml" and by_path["m.xml"]["driver"] == "LandXML"
    assert by_path["m.ply"]["kind"] == "mesh" and by_path["m.ply"]["driver"] == "PLY"
    written = report["counts"]["triangles_written"]
    assert report["counts"]["trimmed_concavity"] > 0
    assert by_path["m.xml"]["faces"] == written == by_path["m.gpkg"]["features"]["triangles"]
    assert written == int(result.keep.sum()) < len(result.tin.triangles)
    assert result.written == [str(tmp_path / n) for n in ("m.xml", "m.ply", "m.gpkg", "r.json")]
    doc = parse(tmp_path / "m.xml")
    assert len(doc["faces"]) == written
    # meuse is in EPSG:28992 (Amersfoort / RD New, metres): x 178605..181390, y 329714..333611
    assert doc["units"].get("linearUnit") == "meter" and doc["coord"]["epsgCode"] == "28992"
    assert (doc["nez"][:, 0] > 329_000).all() and (doc["nez"][:, 1] < 182_000).all()
    assert (orient(doc["nez"][:, [1, 0]], doc["faces"] - 1) > 0).all()
    # the points written are exactly the vertices of the kept triangles, bit for bit
    used = np.unique(result.tin.triangles[result.keep])
    assert np.array_equal(
        bits(np.sort(doc["nez"][:, 2])), bits(np.sort(result.tin.points[used, 2]))
    )


def test_cli_existing_landxml_refused_before_any_work(tmp_path, cli):
    (tmp_path / "m.xml").write_bytes(b"precious")
    result = cli.run(MEUSE, "-o", "m.gpkg", "-o", "m.xml", cwd=tmp_path, code=1)
    assert result.output.strip() == "Error: m.xml already exists; use --overwrite to replace it"
    assert sorted(os.listdir(tmp_path)) == ["m.xml"]
    assert (tmp_path / "m.xml").read_bytes() == b"precious"


def test_cli_driver_name_and_bad_extension(tmp_path, cli):
    result = cli.run(MEUSE, "-o", "surface.txt", "-f", "landxml", cwd=tmp_path)
    assert parse(tmp_path / "surface.txt")["definition"]["surfType"] == "TIN"
    result = cli.run(MEUSE, "-o", "surface.lxml", cwd=tmp_path, code=2)
    assert "cannot tell the output format" in result.output
    assert ".landxml" in result.output and ".xml" in result.output


def test_run_geographic_input_fails_before_writing(tmp_path):
    lonlat = tmp_path / "ll.csv"
    lonlat.write_text("lon,lat,alt\n5.1,52.1,1\n5.2,52.1,2\n5.15,52.2,3\n5.3,52.3,4\n")
    with pytest.raises(CRSError, match="projected coordinates") as err:
        run(
            Job(inputs=[lonlat], crs="EPSG:4326", outputs=[tmp_path / "t.gpkg", tmp_path / "s.xml"])
        )
    assert err.value.written == []
    assert sorted(os.listdir(tmp_path)) == ["ll.csv"]


def test_cli_geographic_input_is_one_error_line(tmp_path, cli):
    lonlat = tmp_path / "ll.csv"
    lonlat.write_text("lon,lat,alt\n5.1,52.1,1\n5.2,52.1,2\n5.15,52.2,3\n5.3,52.3,4\n")
    result = cli.run(
        "ll.csv", "--crs", "EPSG:4326", "-o", "t.gpkg", "-o", "s.xml", cwd=tmp_path, code=1
    )
    errors = [line for line in result.stderr.splitlines() if line.startswith("Error: ")]
    assert len(errors) == 1 and "projected coordinates" in errors[0]
    assert sorted(os.listdir(tmp_path)) == ["ll.csv"]


def test_cli_no_crs_warns_that_units_are_metres(tmp_path, cli):
    # meuse.csv without its .prj: no CRS at all
    (tmp_path / "m.csv").write_bytes(open(MEUSE, "rb").read())
    result = cli.run("m.csv", "-o", "s.xml", cwd=tmp_path)
    assert "Warning: no CRS: the LandXML surface is written in metres" in result.output
    doc = parse(tmp_path / "s.xml")
    assert doc["units"].get("linearUnit") == "meter" and doc["coord"] is None


def test_breaklines_go_to_source_data_as_chains(tmp_path):
    """The constrained edges are written as Surface/SourceData/Breaklines, one Breakline per
    chain (northing easting elevation), hard and soft told apart; the faces come after."""
    rng = np.random.default_rng(3)
    xy = rng.random((300, 2)) * 100 + [500000.0, 6000000.0]
    ridge = np.column_stack([np.full(6, 500050.5), np.linspace(6000005.0, 6000095.0, 6)])
    road = np.array([[500010.0, 6000020.0], [500030.0, 6000040.0], [500080.0, 6000045.0]])
    pts = np.vstack([xy, ridge, road])
    z = np.concatenate([np.zeros(300), np.full(6, 9.0), np.full(3, 4.0)])
    seg = [[300 + i, 301 + i] for i in range(5)] + [[306, 307], [307, 308]]
    kinds = ["hard"] * 5 + ["soft"] * 2
    tin = tinbuild.triangulate(np.column_stack([pts, z]), segments=seg, segment_kinds=kinds)
    out = tmp_path / "b.xml"
    info = write_landxml(out, tin, crs="EPSG:25832")
    tree = ET.parse(out)
    surface = tree.getroot().find(f"{NS}Surfaces/{NS}Surface")
    children = [c.tag for c in surface]
    assert children == [NS + "SourceData", NS + "Definition"]
    lines = surface.findall(f"{NS}SourceData/{NS}Breaklines/{NS}Breakline")
    assert len(lines) == info["breaklines"] >= 2
    got = {}
    for line in lines:
        nez = np.array(line.find(f"{NS}PntList3D").text.split(), float).reshape(-1, 3)
        got.setdefault(line.get("desc"), []).append(nez)
    # every constrained edge is a consecutive pair of exactly one chain of its kind
    pairs = {"hard": set(), "soft": set()}
    for desc, chains in got.items():
        for nez in chains:
            for p, q in zip(nez[:-1], nez[1:], strict=True):
                pairs[desc].add(frozenset([(p[1], p[0], p[2]), (q[1], q[0], q[2])]))
    want = {"hard": set(), "soft": set()}
    for e in np.flatnonzero(tin.edge_constraint):
        a, b = tin.edge_table[e, :2]
        want["hard" if tin.edge_constraint[e] == 1 else "soft"].add(
            frozenset([tuple(tin.points[a]), tuple(tin.points[b])])
        )
    assert pairs == want
    # the ridge's points, plus the point where the road crosses it (a point of both chains)
    crossing = {(y, x, z) for x, y, z in tin.points[tin.input_index < 0]}
    assert len(crossing) == 1
    hard = {tuple(p) for nez in got["hard"] for p in nez}
    assert hard == {(y, x, 9.0) for x, y in ridge} | crossing
    assert crossing <= {tuple(p) for nez in got["soft"] for p in nez}


def test_no_source_data_without_breaklines(tin, tmp_path):
    write_landxml(tmp_path / "plain.xml", tin, crs="EPSG:25832")
    assert b"SourceData" not in (tmp_path / "plain.xml").read_bytes()
