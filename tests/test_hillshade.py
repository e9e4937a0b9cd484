"""The --preview quick-look: hillshade of known planes, PNG written atomically."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from affine import Affine

from tinbuild.errors import OutputError
from tinbuild.hillshade import hillshade


def test_hillshade_of_planes():
    rows, cols = np.mgrid[0:20, 0:30].astype(float)
    flat = np.zeros((20, 30))
    np.testing.assert_allclose(hillshade(flat, 1.0, 1.0), math.sin(math.radians(45.0)))
    # a slope of 45 degrees facing north-west (rising to the south-east) faces the sun
    x = cols * 2.0
    y = -rows * 2.0
    z = (x - y) / math.sqrt(2.0)  # gradient of length 1, direction south-east (uphill)
    shade = hillshade(z, 2.0, 2.0, azimuth=315.0, altitude=45.0)
    np.testing.assert_allclose(shade, 1.0, atol=1e-12)
    # the same slope lit from the south-east is at grazing 0
    shade = hillshade(z, 2.0, 2.0, azimuth=135.0, altitude=45.0)
    np.testing.assert_allclose(shade, 0.0, atol=1e-12)
    holes = z.copy()
    holes[5, 5] = np.nan
    assert np.isnan(hillshade(holes, 2.0, 2.0)[5, 5])


def test_write_preview(tmp_path):
    pytest.importorskip("matplotlib")
    rasterio = pytest.importorskip("rasterio")
    from tinbuild.io.write.raster_out import write_preview

    dem = tmp_path / "dem.tif"
    rows, cols = np.mgrid[0:300, 0:500].astype(np.float32)
    z = 100 + 20 * np.sin(cols / 40) * np.cos(rows / 30)
    z[:50, :50] = -9999.0
    with rasterio.open(
        dem, "w", driver="GTiff", width=500, height=300, count=1, dtype="float32",
        transform=Affine(1, 0, 0, 0, -1, 300), nodata=-9999.0,
    ) as ds:  # fmt: skip
        ds.write(z, 1)
    png = tmp_path / "look.png"
    info = write_preview(dem, png, max_side=250)
    assert (info["width"], info["height"]) == (250, 150)
    import matplotlib.image

    img = matplotlib.image.imread(png)
    assert img.shape == (150, 250, 4)
    assert (img[:20, :20, 3] == 0).all() and (img[100:, 100:, 3] == 1).all()
    with pytest.raises(OutputError, match="exists"):
        write_preview(dem, png)
    with pytest.raises(OutputError, match="png"):
        write_preview(dem, tmp_path / "look.jpg")
    assert sorted(os.listdir(tmp_path)) == ["dem.tif", "look.png"]
