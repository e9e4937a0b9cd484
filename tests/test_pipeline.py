"""The pipeline as a library: Job, run(), Result, the steps one by one, the same files as the
command writes, from any thread."""

import json
import math
import os
import pickle
import threading

import numpy as np
import pytest
from click.testing import CliRunner

from tinbuild import Job, run
from tinbuild.cli.main import cli
from tinbuild.errors import Cancelled, InputError, OutputError, ParameterError
from tinbuild.pipeline import STEPS, Result, RunState

pyogrio = pytest.importorskip("pyogrio")
rasterio = pytest.importorskip("rasterio")

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MEUSE = os.path.join(REPO, "sample_data", "meuse.csv")


def _triangles(path):
    meta, _, geometry, fields = pyogrio.raw.read(path, layer="triangles")
    return geometry, {name: values for name, values in zip(meta["fields"], fields, strict=True)}


def _cells(path):
    with rasterio.open(path) as ds:
        return ds.read(1), ds.transform, ds.crs


def _same_outputs(a_stem, b_stem):
    ga, fa = _triangles(a_stem + ".gpkg")
    gb, fb = _triangles(b_stem + ".gpkg")
    assert len(ga) == len(gb) == 296
    assert list(ga) == list(gb)  # the same triangles, in the same order, byte for byte
    assert fa.keys() == fb.keys()
    for name in fa:
        np.testing.assert_array_equal(fa[name], fb[name])
    va, ta, ca = _cells(a_stem + ".tif")
    vb, tb, cb = _cells(b_stem + ".tif")
    assert (ta, ca) == (tb, cb)
    np.testing.assert_array_equal(va, vb)
    assert (va != -9999).sum() > 1000  # a real DEM, not an empty one


def test_run_writes_what_the_command_writes(tmp_path):
    a = str(tmp_path / "a")
    result = run(Job(inputs=[MEUSE], outputs=[a + ".gpkg", a + ".tif"], res=50))
    b = str(tmp_path / "b")
    cli_result = CliRunner().invoke(
        cli, [MEUSE, "-o", b + ".gpkg", "-o", b + ".tif", "--res", "50"]
    )
    assert cli_result.exit_code == 0, cli_result.output
    _same_outputs(a, b)
    assert isinstance(result, Result)
    assert result.written == [a + ".tif", a + ".gpkg"]  # DEMs first
    assert [o["kind"] for o in result.outputs] == ["raster", "vector"]
    assert result.grid.res == (50.0, 50.0)
    assert len(result.tin.triangles) == 296 and result.keep is None
    assert result.cloud.crs.to_epsg() == 28992
    assert {"read", "trim", "write", "total"} <= set(result.seconds)


def test_run_in_a_thread_writes_the_same(tmp_path):
    a = str(tmp_path / "a")
    run(Job(inputs=[MEUSE], outputs=[a + ".gpkg", a + ".tif"], res=50))
    c = str(tmp_path / "c")
    box = {}

    def work():
        try:
            box["result"] = run(Job(inputs=[MEUSE], outputs=[c + ".gpkg", c + ".tif"], res=50))
        except BaseException as exc:  # pragma: no cover - reported below
            box["error"] = exc

    t = threading.Thread(target=work)
    t.start()
    t.join(600)
    assert "error" not in box, box.get("error")
    _same_outputs(a, c)


def test_report_is_what_the_command_writes(tmp_path):
    a, b = tmp_path / "a.gpkg", tmp_path / "b.gpkg"
    result = run(Job(inputs=[MEUSE], outputs=[a], concavity="auto", report=tmp_path / "a.json"))
    r = CliRunner().invoke(cli, [MEUSE, "-o", str(b), "--concavity", "auto", "--report", "-"])
    assert r.exit_code == 0, r.output
    from_cli = json.loads(r.stdout)
    from_file = json.loads((tmp_path / "a.json").read_text())
    from_result = json.loads(json.dumps(result.report))
    for doc in (from_cli, from_file, from_result):  # all but the timings and the output names
        doc.pop("seconds")
        doc.pop("outputs")
        doc["breaklines"].pop("seconds")
    assert from_cli == from_result == from_file
    assert from_file["counts"]["trimmed_concavity"] > 0
    assert result.written == [str(a), str(tmp_path / "a.json")]


def test_job_from_an_array(tmp_path):
    rng = np.random.default_rng(3)
    xyz = np.column_stack([rng.uniform(0, 100, 500) + 5e5, rng.uniform(0, 100, 500) + 6e6,
                           rng.uniform(10, 20, 500)])  # fmt: skip
    out = tmp_path / "dem.tif"
    result = run(
        Job(
            points=xyz,
            crs="EPSG:25832",
            outputs=[out],
            res=5,
            bounds=(5e5, 6e6, 5e5 + 100, 6e6 + 100),
        )
    )
    values, transform, crs = _cells(out)
    assert crs.to_epsg() == 25832 and values.shape == (20, 20)
    # every data cell is the linear interpolation of the TIN at the cell centre
    cols, rows = np.meshgrid(np.arange(20), np.arange(20))
    xs = transform.c + (cols + 0.5) * transform.a
    ys = transform.f + (rows + 0.5) * transform.e
    z = result.tin.interpolate(np.column_stack([xs.ravel(), ys.ravel()])).reshape(20, 20)
    data = values != -9999
    assert data.sum() > 300
    np.testing.assert_allclose(values[data], z[data], rtol=0, atol=1e-4)
    assert np.isnan(z[~data]).all()
    assert result.cloud.sources == ["<array>"]


def test_parameter_errors_name_the_parameter(tmp_path):
    out = str(tmp_path / "d.tif")
    with pytest.raises(ParameterError) as err:
        Job(inputs=[MEUSE], outputs=[out], like=MEUSE, res=1).validate()
    assert err.value.param == "like"
    assert str(err.value) == "like copies the whole grid; it cannot be combined with res"
    assert err.value.render(lambda n: "--" + n) == (
        "--like copies the whole grid; it cannot be combined with --res"
    )
    with pytest.raises(ParameterError) as err:
        Job(inputs=[MEUSE], outputs=[out], tolerance=math.nan)
    assert err.value.param == "tolerance"
    with pytest.raises(ParameterError) as err:
        Job(inputs=[MEUSE], outputs=[str(tmp_path / "d.asc")], nodata="nan").validate()
    assert err.value.param == "nodata" and "cannot use nodata nan" in str(err.value)
    with pytest.raises(ParameterError) as err:
        Job(inputs=[MEUSE], outputs=[str(tmp_path / "t.gpkg")], also="slope").validate()
    assert err.value.param == "also"
    with pytest.raises(ParameterError) as err:
        Job(inputs=["-"], outputs=[out]).validate()
    assert err.value.param == "stdin"
    # typed errors survive a trip to another process (a tile worker)
    again = pickle.loads(pickle.dumps(err.value))
    assert type(again) is ParameterError and again.param == "stdin"
    assert str(again) == str(err.value)


def test_validate_reads_no_data_and_refuses_to_clobber(tmp_path):
    existing = tmp_path / "t.gpkg"
    existing.write_bytes(b"old")
    with pytest.raises(OutputError, match="already exists; use overwrite"):
        run(Job(inputs=[MEUSE], outputs=[existing]))
    assert existing.read_bytes() == b"old"
    with pytest.raises(InputError, match="input file not found"):
        Job(inputs=[tmp_path / "missing.csv"], outputs=[tmp_path / "x.gpkg"]).validate()
    assert os.listdir(tmp_path) == ["t.gpkg"]


def test_validate_warns_about_options_that_do_not_apply(tmp_path):
    told = []
    plan = Job(inputs=[MEUSE], outputs=[tmp_path / "t.gpkg"], res=2, contour_base=1).validate(
        warn=told.append
    )
    assert told == plan.warnings
    assert told == [
        "contour_base only applies with contours; ignored",
        "res only apply to a DEM output (.tif .asc); ignored",
    ]
    assert [type(o).__name__ for o in plan.outputs] == ["VectorTinOutput"]


def test_cancel_stops_the_run_and_writes_nothing(tmp_path):
    stop = threading.Event()
    stop.set()
    with pytest.raises(Cancelled) as err:
        run(Job(inputs=[MEUSE], outputs=[tmp_path / "t.gpkg"]), cancel=stop)
    assert err.value.written == []
    assert os.listdir(tmp_path) == []
    calls = []

    def cancel_while_writing():  # stops during the second output
        calls.append(1)
        return len(calls) > 9

    with pytest.raises(Cancelled) as err:
        run(Job(inputs=[MEUSE], outputs=[tmp_path / "a.tif", tmp_path / "b.gpkg"], res=20),
            cancel=cancel_while_writing)  # fmt: skip
    assert sorted(os.listdir(tmp_path)) == sorted(err.value.written)


def test_progress_reports_each_output(tmp_path):
    seen = []
    result = run(Job(inputs=[MEUSE], outputs=[tmp_path / "a.tif"], res=10),
                 progress=lambda label, done, total: seen.append((label, done, total)))  # fmt: skip
    assert seen and all(label == f"writing {tmp_path / 'a.tif'}" for label, _, _ in seen)
    assert seen[-1][1] == seen[-1][2] == result.grid.width * result.grid.height > 100_000


def test_steps_run_one_by_one(tmp_path):
    """Each step is a function of the run state: here the first ones, then the last, alone."""
    job = Job(inputs=[MEUSE], outputs=[tmp_path / "t.gpkg"], concavity=300.0)
    state = RunState(job=job, result=Result(job=job))
    state.plan = job.validate()
    names = [s.__name__ for s in STEPS]
    assert names == ["read", "clean", "constrain", "triangulate", "trim", "grid", "contours",
                     "volume", "write"]  # fmt: skip
    read, clean, constrain, triangulate, trim, grid, contours, volume, write = STEPS
    read(state)
    assert state.xyz.shape == (155, 3)
    clean(state)
    constrain(state)
    assert state.line_sets == [] and state.clip_area is None
    triangulate(state)
    assert len(state.result.tin.triangles) == 296
    trim(state)
    kept = int(state.result.keep.sum())
    assert 0 < kept < 296 and state.result.trim_report.removed_concavity == 296 - kept
    grid(state)
    assert state.result.grid is None  # no DEM output
    contours(state)
    volume(state)
    assert state.result.volume is None  # no base
    assert not os.path.exists(tmp_path / "t.gpkg")
    write(state)
    _, fields = _triangles(str(tmp_path / "t.gpkg"))
    assert len(fields["id"]) == kept


def test_too_few_points_from_an_array(tmp_path):
    with pytest.raises(InputError, match="2 point\\(s\\) read from the points array"):
        run(Job(points=[[0, 0, 1], [1, 0, 2]], outputs=[tmp_path / "t.gpkg"]))
    assert os.listdir(tmp_path) == []


def test_co_given_as_one_string_is_one_creation_option(tmp_path):
    """Job(co="COMPRESS=DEFLATE") was read letter by letter ("'C' is not of the form
    NAME=VALUE"); one string is one creation option, as one --co is."""
    assert Job(inputs=[MEUSE], outputs=["d.tif"], co="compress=DEFLATE").co == {
        "COMPRESS": "DEFLATE"
    }
    result = run(Job(inputs=[MEUSE], outputs=[tmp_path / "d.tif"], res=50, co="COMPRESS=DEFLATE"))
    with rasterio.open(tmp_path / "d.tif") as ds:
        assert ds.compression.name == "deflate"
    assert result.written == [str(tmp_path / "d.tif")]
    with pytest.raises(ParameterError, match="'COMPRESS' is not of the form NAME=VALUE"):
        Job(inputs=[MEUSE], outputs=["d.tif"], co="COMPRESS")
