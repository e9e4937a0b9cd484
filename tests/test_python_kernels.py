"""The kernels as plain Python give the same bits as compiled (tinbuild._jit).

A small job runs every kernel as the plain Python function it is, without importing numba
(tinbuild._jit.python_for). These tests run the same work both ways in one process and compare
every table and every output file; and check, in fresh processes, which path a job takes.
"""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import DATA, load_case, load_found, robustness_cases
from tinbuild import _jit
from tinbuild.errors import TinbuildError
from tinbuild.job import Job
from tinbuild.pipeline import run
from tinbuild.tin import triangulate

REPO = Path(__file__).resolve().parent.parent
MEUSE = str(REPO / "sample_data" / "meuse.csv")
SIMPLE_LAS = str(REPO / "sample_data" / "simple.las")


def _tables(tin) -> dict:
    return {
        "points": tin.points,
        "triangles": tin.triangles,
        "neighbors": tin.neighbors,
        "hull_table": np.asarray(tin.hull_table),
        "edge_table": np.asarray(tin.edge_table),
        "triangle_table": np.asarray(tin.triangle_table),
        "input_index": np.asarray(tin.input_index),
        "point_of_input": np.asarray(tin.point_of_input),
        "stats": {k: v for k, v in tin.stats.as_dict().items() if not k.startswith("seconds")},
    }


def _assert_same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for key in a:
        if isinstance(a[key], np.ndarray):
            assert a[key].dtype == b[key].dtype, key
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
        else:
            assert a[key] == b[key], key


def _both(fn):
    """fn() compiled, then as plain Python. A refusal (a tinbuild error) must be the same both
    ways: then both results are ``("error", type, message)``. (Overflow cannot be made an error
    here: some kernels wrap uint64 on purpose, as numba does, e.g. the text parser's
    Eisel-Lemire path; a wrong wrap shows in the compared bits.)"""
    out = []
    for python in (False, True):
        with _jit.python_kernels(python):
            try:
                out.append(fn())
            except TinbuildError as exc:
                out.append(("error", type(exc), str(exc)))
    return out


def _assert_same_or_refused(compiled, python) -> None:
    if isinstance(compiled, tuple):
        assert python == compiled
    else:
        _assert_same(compiled, python)


SMALL_CASES = [c["csv_file"] for c in robustness_cases() if int(c["n_input"]) <= 3000]


@pytest.mark.parametrize("name", SMALL_CASES)
@pytest.mark.parametrize("offset", [0.0, 5e6])
def test_robustness_case_same_tin_as_python_and_compiled(name, offset):
    xy = load_case(name) + offset
    compiled, python = _both(lambda: _tables(triangulate(xy)))
    _assert_same_or_refused(compiled, python)


@pytest.mark.parametrize("name", ["subnormal_largest_coordinate.csv", "uniformly_tiny_1e-163.csv"])
def test_found_case_same_tin_as_python_and_compiled(name):
    xy = load_found(name)
    compiled, python = _both(lambda: _tables(triangulate(xy)))
    _assert_same_or_refused(compiled, python)


def test_breaklines_same_constrained_tin_as_python_and_compiled():
    pts = load_found("breakline_cascade_points.csv")
    with open(DATA / "found" / "breakline_cascade_segments.csv") as f:
        seg = np.array([[int(v) for v in line.split(",")[:2]] for line in f.readlines()[1:]])

    def build():
        tin = triangulate(pts, segments=seg)
        out = _tables(tin)
        out["constraint"] = np.asarray(tin.edge_constraint)
        return out

    compiled, python = _both(build)
    _assert_same(compiled, python)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.lists(
        st.tuples(st.integers(-6, 6), st.integers(-6, 6), st.integers(0, 3)),
        min_size=3,
        max_size=120,
    ),
    st.sampled_from([1.0, 1e-7, 1e10]),
    st.sampled_from([0.0, 4.5e5, 1e10]),
    st.sampled_from(["first", "mean", "max"]),
)
def test_random_grids_same_tin_as_python_and_compiled(rows, scale, offset, duplicates):
    pts = np.array(rows, dtype=np.float64)
    pts[:, :2] = pts[:, :2] * scale + offset
    compiled, python = _both(lambda: _tables(triangulate(pts, duplicates=duplicates)))
    _assert_same_or_refused(compiled, python)


@pytest.mark.parametrize("offset", [0.0, 4.5e5])
@pytest.mark.parametrize("trimmed", [False, True])
def test_dem_cells_same_as_python_and_compiled_with_centres_on_edges(offset, trimmed):
    """The raster kernels as Python (their inputs as Python numbers, one band) and compiled
    (bands in threads): the same cells, owners and counters, window by window. The points lie
    on the lattice of the cell centres, so centres fall exactly on vertices and edges (the tie
    rule); a trimmed region has boundary edges inside the grid (pass 2)."""
    from affine import Affine

    from tinbuild.grid import GridSpec, GridWindow
    from tinbuild.rasterize import Rasterizer

    rng = np.random.default_rng(11)
    pts = np.column_stack([rng.integers(0, 30, size=(300, 2)) + offset, rng.normal(size=300)])
    tin = triangulate(pts)
    keep = rng.random(len(tin.triangles)) < 0.8 if trimmed else None
    grid = GridSpec(Affine(0.5, 0.0, offset - 0.25, 0.0, -0.5, offset + 30.25), 62, 61)

    def render():
        r = Rasterizer(tin, grid, keep=keep, window_shape=(20, 25))
        out = {}
        for row in range(0, 61, 20):
            for col in range(0, 62, 25):
                win = GridWindow(row, col, min(20, 61 - row), min(25, 62 - col))
                values, owner, status = r.render(win, dtype="float64")
                out[f"{row},{col}"] = values
                out[f"{row},{col} owner"] = owner
                out[f"{row},{col} status"] = status
        return out

    compiled, python = _both(render)
    _assert_same(compiled, python)
    assert sum(v["cells_in_triangles"] for k, v in python.items() if "status" in k) > 1000
    if trimmed:
        assert sum(v["cells_on_boundary"] for k, v in python.items() if "status" in k) > 0


# --- whole jobs: every output kind ---------------------------------------------------------


def _read_back(path: Path):
    """What a written file holds, comparable between two runs (no timestamps)."""
    suffix = path.suffix.lower()
    if suffix in (".tif", ".asc"):
        import rasterio

        with rasterio.open(path) as ds:
            return ds.read(), ds.transform, ds.crs, ds.tags(1) if suffix == ".tif" else None
    if suffix in (".gpkg", ".shp", ".geojson", ".fgb"):
        import pyogrio

        out = {}
        for layer, _ in pyogrio.list_layers(path):
            meta, _, geom, fields = pyogrio.raw.read(path, layer=layer)
            out[layer] = (
                list(geom),
                [np.asarray(f).tolist() for f in fields],
                np.asarray(meta["fields"]).tolist(),
            )
        return out
    data = path.read_bytes()
    if suffix == ".xml":  # LandXML: the write's date and time differ between the two runs
        data = re.sub(rb'(date|time|timeStamp)="[^"]*"', rb'\1=""', data)
    return data


JOBS = {
    "tin_gpkg_contours": dict(inputs=(MEUSE,), outputs=("t.gpkg",), contours=100.0),
    "dem_also": dict(
        inputs=(MEUSE,), outputs=("d.tif",), res=40, also=("slope", "aspect", "hillshade")
    ),
    "dem_asc_trimmed": dict(inputs=(MEUSE,), outputs=("d.asc",), res=25, max_edge=400.0),
    "shapefile_concave": dict(inputs=(MEUSE,), outputs=("t.shp",), concavity="auto"),
    "landxml_meshes": dict(inputs=(MEUSE,), outputs=("s.xml", "m.ply", "m.obj", "m.2dm")),
    "vector_out": dict(inputs=(MEUSE,), outputs=("t.geojson", "t.fgb")),
    "las_dem": dict(inputs=(SIMPLE_LAS,), outputs=("l.tif", "l.gpkg"), res=2),
    "value": dict(inputs=(MEUSE,), outputs=("v.tif",), value="zinc", res=50),
    "flatten_volume_dxf": dict(
        inputs=(MEUSE,),
        outputs=("f.tif", "f.gpkg", "f.dxf"),
        res=40,
        contours=1.0,
        base=7.0,
        also=("dz",),
        flatten=str(REPO / "sample_data" / "meuse_oxbow.geojson"),
    ),
}


def test_volumes_and_shore_levels_same_as_python_and_compiled():
    """kernels/volume.py (a level, a raster with nodata) and kernels/along.py (a shore partly
    outside the TIN) give the same bits both ways."""
    import shapely

    from tinbuild.flatten import WaterBody, shoreline_levels
    from tinbuild.volume import Base, volumes

    rng = np.random.default_rng(9)
    tin = triangulate(rng.random((500, 3)) * [100, 80, 12] + [3e5, 4e6, 0])
    cells = rng.random((11, 13)) * 12
    cells[3, 4] = cells[8, 1] = np.nan
    bases = (Base(level=6.0), Base(values=cells, x0=3e5 - 7, y0=4e6 + 85, dx=9.0, dy=8.5))
    ring = shapely.Point(3e5 + 90, 4e6 + 40).buffer(35, 8)

    def work():
        rows = [volumes(tin.points, tin.triangles, b) for b in bases]
        body = WaterBody(index=0, features=(0,), shape=ring, area=ring)
        shoreline_levels(tin, [body])
        return {"volumes": np.array([[r.cut, r.fill, r.area] for r in rows]),
                "level": np.array([body.level])}  # fmt: skip

    compiled, python = _both(work)
    _assert_same(compiled, python)


@pytest.mark.parametrize("name", sorted(JOBS))
def test_job_writes_the_same_files_with_python_and_compiled_kernels(name, tmp_path, monkeypatch):
    spec = JOBS[name]
    results = []
    for mode in ("numba", "python"):
        folder = tmp_path / mode
        folder.mkdir()
        monkeypatch.setattr(_jit, "FORCED", mode)
        outs = tuple(str(folder / o) for o in spec["outputs"])
        run(Job(**{**spec, "outputs": outs}))
        results.append({Path(o).name: _read_back(Path(o)) for o in outs})
    compiled, python = results
    assert compiled.keys() == python.keys()
    for key in compiled:
        if isinstance(compiled[key], tuple):  # raster: arrays, transform, crs, tags
            np.testing.assert_array_equal(compiled[key][0], python[key][0], err_msg=key)
            assert compiled[key][1:] == python[key][1:], key
        else:
            assert compiled[key] == python[key], key


# --- which path a job takes ---------------------------------------------------------------


def _run_command(tmp_path, *args, env=None):
    code = (
        "import sys, json\n"
        "from tinbuild.cli.main import main\n"
        "try:\n"
        "    main(sys.argv[1:])\n"
        "except SystemExit as e:\n"
        "    code = e.code\n"
        "print(json.dumps({'numba': 'numba' in sys.modules, 'code': code}))\n"
    )
    environ = dict(os.environ, PYTHONPATH=str(REPO / "src"))
    environ.pop("TINBUILD_KERNELS", None)
    environ.update(env or {})
    proc = subprocess.run(
        [sys.executable, "-c", code, *args],
        cwd=tmp_path,
        env=environ,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1]), proc.stderr


def test_tiny_job_runs_without_numba_also_in_the_writers_threads(tmp_path):
    # the GeoPackage and shapefile writers run kernels in threads of their own
    outs = ["m.tif", "m.gpkg", "m.shp", "m.xml"]
    args = [a for o in outs for a in ("-o", o)]
    seen, err = _run_command(tmp_path, MEUSE, *args, "--res", "40", "--contours", "50", "-q")
    assert seen == {"numba": False, "code": 0}
    assert err == ""
    for o in outs:
        assert (tmp_path / o).stat().st_size > 0


def test_tiny_job_with_a_big_grid_compiles_the_grid(tmp_path):
    # 155 points, but 2.8 million cells: the DEM step runs compiled
    seen, _ = _run_command(tmp_path, MEUSE, "-o", "m.tif", "--res", "2", "-q")
    assert seen == {"numba": True, "code": 0}


def test_kernels_forced_compiled_by_the_environment(tmp_path):
    seen, _ = _run_command(tmp_path, MEUSE, "-o", "m.gpkg", "-q", env={"TINBUILD_KERNELS": "numba"})
    assert seen == {"numba": True, "code": 0}


def test_points_estimate_reads_the_las_header_count(tmp_path):
    import laspy

    from tinbuild.pipeline import _points_estimate

    with laspy.open(SIMPLE_LAS) as f:
        count = f.header.point_count
    assert _points_estimate(Job(inputs=(SIMPLE_LAS,), outputs=("x.gpkg",))) == count
    with open(MEUSE, "rb") as f:
        lines = f.read().count(b"\n") + 1
    assert _points_estimate(Job(inputs=(MEUSE,), outputs=("x.gpkg",))) == lines
    assert _points_estimate(Job(inputs=(MEUSE, SIMPLE_LAS), outputs=("x.gpkg",))) == (lines + count)


def test_python_kernel_returns_python_scalars_as_compiled_ones():
    from tinbuild.kernels.predicates import orient2d

    compiled, python = _both(lambda: orient2d(0.0, 0.0, 1.0, 0.0, 0.0, 1.0))
    assert type(compiled) is type(python) is float
    assert compiled == python == 1.0


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.floats(allow_nan=False, allow_infinity=False, width=64),
            st.sampled_from(["%r", "%.17g", "%.3e", "%.25f", "%d"]),
        ),
        min_size=3,
        max_size=30,
    )
)
def test_text_numbers_parse_to_the_same_doubles_as_python_and_compiled(values):
    # the fast path (Eisel-Lemire) needs Python ints where numpy gives np.int64 (math.ldexp)
    from tinbuild.io.read.text import parse_text_bytes

    def fmt(v, f):
        return str(int(v)) if f == "%d" and abs(v) < 1e18 else (repr(v) if f == "%r" else f % v)

    rows = [f"{fmt(v, f)},{i},{fmt(v, f)}" for i, (v, f) in enumerate(values)]
    data = ("x,y,z\n" + "\n".join(rows) + "\n").encode()
    compiled, python = _both(lambda: parse_text_bytes(data, "t.csv")[0])
    if isinstance(compiled, tuple):  # refused (e.g. too few distinct rows): the same both ways
        assert python == compiled
        return
    np.testing.assert_array_equal(compiled, python)
    expected = [float(r.split(",")[0]) for r in rows]
    np.testing.assert_array_equal(python[:, 0], expected)


ODD_TEXT = {
    "quotes and comments": b'\xef\xbb\xbf# survey\n"x","y","z"\n"1.5","2",3 # c\n\n4,"5.25",6\r\n'
                           b"7,8,9\n",
    "blanks": b"x y z\n  1\t2  3\n4 5 6 # six\n7 8 9e-400\n1e22 2e23 123456789012345678901\n",
    "semicolons and decimal commas": b"x;y;z\n1,5;2,25;3\n4;5,125;6\n7;8;9,0000000000000000001\n",
    "bad number": b"x,y,z\n1,2,3\n4,five,6\n7,8,9\n",
    "field count": b"x,y,z\n1,2,3\n4,5\n7,8,9\n10,11,12,13\n",
    "empty and non-finite": b"x,y,z\n1,2,3\n4,,6\n7,8,nan\n1e999,2,3\n4,5,6\n",
    "too large": b"x,y,z\n1,2,3\n1e308,5,6\n7,8,9\n10,11,12\n",
    "long mantissas": b"x,y,z\n0.1000000000000000055511151231257827,2,3\n"
                      b"9007199254740993,1.7976931348623157e308,4.9e-324\n7,8,9\n",
}  # fmt: skip


@pytest.mark.parametrize("name", sorted(ODD_TEXT))
@pytest.mark.parametrize("skip", [False, True])
def test_text_reader_odd_files_give_the_same_rows_and_errors_both_ways(name, skip):
    """As plain Python the text kernel reads bytes and a list of columns instead of arrays
    (faster): the rows, warnings and error messages are those of the compiled kernel."""
    from tinbuild.io.read.text import parse_text_bytes

    data = ODD_TEXT[name]
    compiled, python = _both(lambda: parse_text_bytes(data, "t.csv", skip_bad_rows=skip))
    if isinstance(compiled[0], str):  # ("error", type, message)
        assert python == compiled
        return
    np.testing.assert_array_equal(compiled[0], python[0])
    assert compiled[0].dtype == python[0].dtype and compiled[1:] == python[1:]
    text = data.decode("utf-8-sig").replace(",", ".") if b";" in data else ""
    if name == "long mantissas":
        assert python[0][0, 0] == float("0.1000000000000000055511151231257827")
    elif text:
        assert python[0][-1, 2] == float("9.0000000000000000001")


@pytest.mark.parametrize("mode", [("--each", "{stem}.tif"), ("--tile-size", "1500", "{tile}.tif")])
def test_batch_of_tiny_files_runs_without_numba(tmp_path, mode):
    # the batch reads the inputs for their extents and certifies each tile outside the steps
    import shutil

    for i in range(3):
        shutil.copy(MEUSE, tmp_path / f"m{i}.csv")
        shutil.copy(MEUSE[:-4] + ".prj", tmp_path / f"m{i}.prj")
    (tmp_path / "out").mkdir()
    *flags, pattern = mode
    inputs = [f"m{i}.csv" for i in range(3)]
    seen, err = _run_command(tmp_path, *inputs, *flags, "-o", f"out/{pattern}", "--res", "40")
    assert seen == {"numba": False, "code": 0}, err
    assert len(list((tmp_path / "out").glob("*.tif"))) >= 3


def test_job_kernels_numba_compiles_a_small_job_to_warm_the_cache(tmp_path):
    code = (
        "import sys, tinbuild\n"
        f"tinbuild.run(tinbuild.Job(inputs=[{MEUSE!r}], outputs=['w.gpkg'], kernels='numba'))\n"
        "print('numba' in sys.modules)\n"
    )
    env = dict(os.environ, PYTHONPATH=str(REPO / "src"), TINBUILD_KERNELS="python")
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=600)  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "True"  # the Job's choice wins over the environment's


def test_job_kernels_must_be_a_known_choice():
    from tinbuild.errors import ParameterError

    with pytest.raises(ParameterError, match="kernels must be one of auto, numba, python"):
        Job(inputs=(MEUSE,), outputs=("x.gpkg",), kernels="fast")


def test_batch_of_many_tiny_files_runs_compiled_once_per_process(tmp_path):
    # 100 files of 155 points took 18 s with every tile's kernels as Python (0.18 s a tile)
    # against 3 s compiled: a batch holding more than PYTHON_POINTS points loads numba once
    import shutil

    copies = _jit.PYTHON_POINTS // 150 + 1
    for i in range(copies):
        shutil.copy(MEUSE, tmp_path / f"m{i}.csv")
        shutil.copy(MEUSE[:-4] + ".prj", tmp_path / f"m{i}.prj")
    (tmp_path / "out").mkdir()
    inputs = [f"m{i}.csv" for i in range(copies)]
    seen, err = _run_command(tmp_path, *inputs, "--each", "-o", "out/{stem}.tif", "--res", "40")
    assert seen == {"numba": True, "code": 0}, err
    assert len(list((tmp_path / "out").glob("*.tif"))) == copies


def test_kernel_pickles_by_name_as_a_function_does():
    import pickle

    from tinbuild.kernels.predicates import orient2d

    orient2d(0.0, 0.0, 1.0, 0.0, 0.0, 1.0)  # (made its plain-Python function or dispatcher)
    assert pickle.loads(pickle.dumps(orient2d)) is orient2d


@pytest.mark.parametrize("n, numba_loaded", [(200, False), (_jit.PYTHON_POINTS + 1, True)])
def test_python_api_triangulate_chooses_the_kernels_by_size(n, numba_loaded):
    code = (
        "import sys, numpy as np, tinbuild\n"
        f"xy = np.random.default_rng(3).uniform(0, 100, ({n}, 2))\n"
        "tin = tinbuild.triangulate(xy)\n"
        "tin.verify()\n"
        "print(len(tin.triangles) > 0, 'numba' in sys.modules)\n"
    )
    env = dict(os.environ, PYTHONPATH=str(REPO / "src"))
    env.pop("TINBUILD_KERNELS", None)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=600)  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["True", str(numba_loaded)]
