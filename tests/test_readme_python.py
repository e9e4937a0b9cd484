"""The README's "From Python" examples, executed as written (from a folder like the repository
root: sample_data/ is there), and what they print checked against what the README says."""

import contextlib
import io
import os
import re

import pytest

import tinbuild

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _examples() -> list[str]:
    with open(os.path.join(REPO, "README.md"), encoding="utf-8") as fh:
        text = fh.read()
    section = text.split("\n## From Python\n", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```python\n(.*?)```", section, flags=re.S)


def test_the_section_has_its_four_examples():
    assert len(_examples()) == 4


@pytest.mark.parametrize("k", range(4))
def test_readme_example_runs(k, tmp_path, monkeypatch):
    os.symlink(os.path.join(REPO, "sample_data"), tmp_path / "sample_data")
    monkeypatch.chdir(tmp_path)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(_examples()[k], f"README example {k + 1}", "exec"), {})
    lines = out.getvalue().splitlines()
    if k == 0:
        assert lines[0] == "['meuse.tif', 'meuse.gpkg']"
        built, kept = (int(v) for v in lines[1].split())
        assert built == 296 and 0 < kept < built  # concavity auto peels some
        assert lines[2].endswith("(50.0, 50.0)")
        assert int(lines[3]) == kept
        assert os.path.getsize("meuse.gpkg") > 0 and os.path.getsize("meuse.tif") > 0
    elif k == 1:
        assert lines == ["dem_slope.tif"]
        assert os.path.exists("dem_hillshade.tif") and os.path.exists("dem.tif")
    elif k == 2:  # the raster and the simplified TINs
        points_in, kept, within = lines[0].split()
        assert int(points_in) == 1088 and 3 < int(kept) < 1088 // 2 and within == "True"
        assert 0 < float(lines[1]) < 0.25
        n, worst, triangles = lines[2].split()
        assert int(n) == 100 and float(worst) > 0.25 and int(triangles) > 100
        assert os.path.exists("gully_simplified.gpkg")
    else:
        assert lines == ["100"]
        assert os.path.exists("five.gpkg") and os.path.exists("five.tif")


def test_all_lists_every_exported_name():
    for name in tinbuild.__all__:
        assert getattr(tinbuild, name) is not None
    for name in ("Job", "run", "Result", "ParameterError", "Cancelled"):
        assert name in tinbuild.__all__
