"""Conventions of the ecosystem (issue 13): resumable reruns, progress without a terminal."""

import os
import re

from tinbuild import Job, run

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MEUSE = os.path.join(REPO, "sample_data", "meuse.csv")


def test_skip_existing_does_nothing_when_every_output_is_there(tmp_path, cli):
    outs = ["-o", tmp_path / "t.gpkg", "-o", tmp_path / "d.tif", "--res", "50"]
    cli.run(MEUSE, *outs, "--also", "slope", "--skip-existing")
    stamps = {n: os.stat(tmp_path / n).st_mtime_ns for n in os.listdir(tmp_path)}
    r = cli.run(MEUSE, *outs, "--also", "slope", "--skip-existing", "-v")
    assert "every output exists (--skip-existing): nothing to do" in r.output
    assert {n: os.stat(tmp_path / n).st_mtime_ns for n in os.listdir(tmp_path)} == stamps
    result = run(Job(inputs=[MEUSE], outputs=[tmp_path / "t.gpkg", tmp_path / "d.tif"], res=50,
                     also="slope", skip_existing=True))  # fmt: skip
    assert result.skipped and result.written == [] and result.tin is None


def test_skip_existing_with_only_some_outputs_names_them(tmp_path, cli):
    outs = ["-o", tmp_path / "t.gpkg", "-o", tmp_path / "d.tif", "--res", "50", "--also", "slope"]
    cli.run(MEUSE, *outs)
    os.unlink(tmp_path / "d_slope.tif")  # a crash after some outputs of an older version
    before = sorted(os.listdir(tmp_path))
    r = cli.run(MEUSE, *outs, "--skip-existing", code=1)
    last = r.output.strip().splitlines()[-1]
    assert last.startswith("Error: ") and "d_slope.tif not" in last and "--overwrite" in last
    assert sorted(os.listdir(tmp_path)) == before
    r = cli.run(MEUSE, *outs, "--skip-existing", "--overwrite", code=2)
    assert "--skip-existing and --overwrite exclude each other" in r.output


def test_progress_prints_gdal_style_without_a_terminal(tmp_path, cli):
    r = cli.run(MEUSE, "-o", tmp_path / "d.tif", "-o", tmp_path / "t.gpkg", "--res", "5",
                "--progress", stdout="")  # fmt: skip
    lines = [line for line in r.output.splitlines() if "done." in line]
    dots = "0...10...20...30...40...50...60...70...80...90...100 - done."
    assert lines == [
        f"writing {tmp_path / 'd.tif'}: {dots}",
        f"writing {tmp_path / 't.gpkg'}: {dots}",
    ]
    quiet = cli.run(MEUSE, "-o", tmp_path / "q.tif", "--res", "5", "--progress", "-q")
    assert not re.search(r"\d\.\.\.", quiet.output)


def _two_point_layers(path):
    import fiona

    schema = {"geometry": "Point", "properties": {"elev": "float"}}
    for name, shift in (("survey_a", 0.0), ("survey_b", 1000.0)):
        with fiona.open(path, "w", driver="GPKG", layer=name, schema=schema,
                        crs="EPSG:25832") as dst:  # fmt: skip
            for k, (x, y) in enumerate([(0, 0), (10, 0), (0, 10), (10, 10), (5, 4)]):
                dst.write({"geometry": {"type": "Point", "coordinates": (x + shift, y)},
                           "properties": {"elev": float(k)}})  # fmt: skip
    line_schema = {"geometry": "LineString", "properties": {}}
    with fiona.open(path, "w", driver="GPKG", layer="kerbs", schema=line_schema,
                    crs="EPSG:25832") as dst:  # fmt: skip
        dst.write({"geometry": {"type": "LineString", "coordinates": [(0, 0), (5, 5)]},
                   "properties": {}})  # fmt: skip


def test_layer_names_the_points_of_a_multi_layer_file(tmp_path, cli):
    src = tmp_path / "survey.gpkg"
    _two_point_layers(src)
    r = cli.run(src, "--z", "elev", "-o", tmp_path / "t.gpkg", code=1)
    assert r.output.strip().splitlines()[-1] == (
        f"Error: {src}: 2 of its layers hold points (survey_a, survey_b); name one with --layer"
    )
    result = run(Job(inputs=[src], z="elev", layer="survey_b", outputs=[tmp_path / "b.gpkg"]))
    assert result.cloud.xyz[:, 0].min() == 1000.0 and len(result.cloud.xyz) == 5
    r = cli.run(src, "--z", "elev", "--layer", "nope", "-o", tmp_path / "n.gpkg", code=1)
    assert "no layer named 'nope' (layers: survey_a, survey_b, kerbs)" in r.output
    assert sorted(os.listdir(tmp_path)) == ["b.gpkg", "survey.gpkg"]


def test_layer_on_text_inputs_is_ignored_with_a_warning(tmp_path, cli):
    r = cli.run(MEUSE, "--layer", "x", "-o", tmp_path / "t.gpkg")
    assert "Warning: --layer names a layer of vector inputs, and no input is one; ignored" in (
        r.output
    )


def test_cli_says_how_many_noise_points_it_left_out(tmp_path, cli):
    import laspy
    import numpy as np

    las = laspy.read(os.path.join(REPO, "tests", "data", "autzen_trim.laz"))
    cls = np.asarray(las.classification).copy()
    cls[:10] = 7  # real lidar, ten points marked as low noise
    las.classification = cls
    las.write(str(tmp_path / "n.las"))
    r = cli.run(tmp_path / "n.las", "-o", tmp_path / "t.gpkg", "-v")
    assert "left out 10 noise (class 7/18) point(s) by default (--classes all keeps them)" in (
        r.output
    )
    r = cli.run(tmp_path / "n.las", "-o", tmp_path / "a.gpkg", "--classes", "all",
                "--report", tmp_path / "r.json")  # fmt: skip
    import json

    report = json.loads((tmp_path / "r.json").read_text())
    assert report["options"]["classes"] == "all" and report["counts"]["class_filtered"] == 0
