"""-f COG: Cloud-Optimized GeoTIFFs (GDAL's COG driver, by copy), the DEM and its siblings."""

import os
import shutil
import subprocess

import numpy as np
import pytest

from tinbuild import Job, run

rasterio = pytest.importorskip("rasterio")

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MEUSE = os.path.join(REPO, "sample_data", "meuse.csv")


def _layout(path):
    with rasterio.open(path) as ds:
        return ds.tags(ns="IMAGE_STRUCTURE").get("LAYOUT"), ds.overviews(1), ds.read(1)


def test_cog_dem_and_siblings_are_cogs_with_the_same_cells(tmp_path, cli):
    cli.run(MEUSE, "-o", tmp_path / "g.tif", "--res", "4", "--also", "aspect,hillshade")
    cli.run(MEUSE, "-o", tmp_path / "c.tif", "--res", "4", "--also", "aspect,hillshade",
            "-f", "COG")  # fmt: skip
    for stem in ("", "_aspect", "_hillshade"):
        layout, overviews, cog = _layout(tmp_path / f"c{stem}.tif")
        assert layout == "COG"
        assert overviews  # 700 x 975 cells: the driver made overviews
        with rasterio.open(tmp_path / f"g{stem}.tif") as ds:
            assert ds.tags(ns="IMAGE_STRUCTURE").get("LAYOUT") != "COG"
            np.testing.assert_array_equal(cog, ds.read(1))
    assert sorted(os.listdir(tmp_path)) == sorted(
        f"{s}{x}.tif" for s in "cg" for x in ("", "_aspect", "_hillshade")
    )


@pytest.mark.skipif(shutil.which("gdalinfo") is None, reason="gdalinfo (gdal-bin) not installed")
def test_gdalinfo_says_layout_cog(tmp_path, cli):
    out = tmp_path / "c.tif"
    cli.run(MEUSE, "-o", out, "--res", "10", "-f", "COG", "--co", "COMPRESS=ZSTD")
    info = subprocess.run(["gdalinfo", str(out)], capture_output=True, text=True, check=True)
    assert "LAYOUT=COG" in info.stdout and "COMPRESSION=ZSTD" in info.stdout


def test_cog_for_every_dem_of_a_run_with_a_tin_too(tmp_path):
    result = run(Job(inputs=[MEUSE], outputs=[tmp_path / "t.gpkg", tmp_path / "d.tif"],
                     driver="COG", res=20))  # fmt: skip
    assert [o["driver"] for o in result.outputs] == ["COG", "GPKG"]
    assert _layout(tmp_path / "d.tif")[0] == "COG"


def test_bad_cog_option_writes_nothing(tmp_path, cli):
    r = cli.run(MEUSE, "-o", tmp_path / "c.tif", "--res", "10", "-f", "COG",
                "--co", "COMPRESS=NOPE", code=1)  # fmt: skip
    assert r.output.strip().splitlines()[-1].startswith("Error: ")
    assert os.listdir(tmp_path) == []
