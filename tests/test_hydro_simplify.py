"""Hydro-flattening, volumes and DXF with the simplification (--z-tolerance / --max-points)
and with a raster as input: the water stays flat at its level, the volume is the simplified
TIN's (against an independent shapely integration), the DXF holds the kept triangles."""

import json
import os

import numpy as np
import pytest
import shapely

from test_dxf import faces_of
from test_volume import _shapely_volume
from tinbuild import Job, run

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SAMPLE = os.path.join(REPO, "sample_data")
MEUSE = os.path.join(SAMPLE, "meuse.csv")
OXBOW = os.path.join(SAMPLE, "meuse_oxbow.geojson")
GULLY = os.path.join(SAMPLE, "west_bijou_gully.asc")


def _wet(tin, water):
    c = tin.points[tin.triangles][:, :, :2].mean(axis=1)
    return shapely.contains_xy(water, c[:, 0], c[:, 1])


def _kept(result):
    return result.tin.triangles if result.keep is None else result.tin.triangles[result.keep]


def _water(path):
    with open(path) as f:
        return shapely.union_all([shapely.geometry.shape(g["geometry"])
                                  for g in json.load(f)["features"]])  # fmt: skip


def test_flatten_with_z_tolerance_keeps_the_water_flat_and_its_level(tmp_path):
    """--flatten with --z-tolerance failed with a TypeError (the simplification let go of the
    points the water's triangles were counted from); now the water is flat at the level of the
    run without the simplification, and the shore vertices are all kept."""
    full = run(Job(inputs=[MEUSE], outputs=[tmp_path / "full.gpkg"], flatten=OXBOW))
    simple = run(Job(inputs=[MEUSE], outputs=[tmp_path / "s.gpkg", tmp_path / "s.dxf"],
                     flatten=OXBOW, z_tolerance=2.0))  # fmt: skip
    level = full.flatten.bodies[0].level
    assert simple.flatten.bodies[0].level == level
    assert simple.simplified.kept < len(full.tin.points) - 20
    water, tin = _water(OXBOW), simple.tin
    wet = _wet(tin, water)
    assert wet.sum() >= 4 and (tin.points[tin.triangles[wet], 2] == level).all()
    assert (simple.report["flatten"]["water_bodies"][0]["points_dropped"]
            == full.report["flatten"]["water_bodies"][0]["points_dropped"])  # fmt: skip
    shore = shapely.get_coordinates(water.exterior)[:-1]
    on_tin = {tuple(p) for p in tin.points[:, :2].tolist()}
    assert all(tuple(p) in on_tin for p in shore.tolist())
    assert len(faces_of(tmp_path / "s.dxf")) == len(_kept(simple))


def test_a_raster_input_flattened_and_simplified_to_a_budget(tmp_path):
    """The gully's DEM as points, a pond drawn over its floor, --max-points: the pond's
    triangles are flat at the lowest ground along its shore, every one at the same level."""
    pond = shapely.Point(559765, 4380340).buffer(12, 8)
    feature = {"type": "Feature", "properties": {}, "geometry": shapely.geometry.mapping(pond)}
    collection = {"type": "FeatureCollection", "features": [feature]}
    (tmp_path / "pond.geojson").write_text(json.dumps(collection))
    r = run(Job(inputs=[GULLY], outputs=[tmp_path / "g.gpkg"], flatten=tmp_path / "pond.geojson",
                max_points=300))  # fmt: skip
    assert r.simplified.kept <= 300 + len(shapely.get_coordinates(pond)) - 1
    body = r.report["flatten"]["water_bodies"][0]
    assert body["level_from"] == "shoreline" and body["points_dropped"] > 20
    wet = _wet(r.tin, pond)
    assert wet.sum() >= 6 and (r.tin.points[r.tin.triangles[wet], 2] == body["level"]).all()


@pytest.mark.parametrize("inputs, extra", [(MEUSE, {"max_points": 60}),
                                           (GULLY, {"z_tolerance": 0.5})])  # fmt: skip
def test_volumes_are_the_simplified_tins(tmp_path, inputs, extra):
    """--base with the simplification: the volume is that of the simplified TIN's kept
    triangles (an exact shapely integration over its hull), not that of every point."""
    level = 7.0 if inputs == MEUSE else 1700.0
    job = dict(inputs=[inputs], outputs=[tmp_path / "v.gpkg"], base=level, overwrite=True)
    full, simple = run(Job(**job)), run(Job(**job, **extra))
    tin = simple.tin
    assert len(tin.points) < len(full.tin.points) / 2
    hull = shapely.convex_hull(shapely.multipoints(tin.points[:, :2]))
    cut, fill = _shapely_volume(tin.points, _kept(simple), level, hull)
    total = simple.volume.total
    assert total.cut == pytest.approx(cut, rel=1e-9) and total.fill == pytest.approx(fill, rel=1e-9)
    assert total.cut != full.volume.total.cut
    assert np.isclose(total.area, hull.area, rtol=1e-12)
