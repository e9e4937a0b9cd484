"""The made-up inputs of the build's warm-up (tinbuild._warm): files that take every reader
through the paths that reach a kernel."""

import json
import os

import numpy as np


def write_las(path: str, x, y, z) -> None:
    """Ground points (class 2) as LAS 1.2 (point format 3, millimetres); LAZ when ``path``
    ends in .laz."""
    import laspy

    header = laspy.LasHeader(point_format=3, version="1.2")
    header.scales = [0.001] * 3
    header.offsets = [float(np.floor(np.min(v))) if len(v) else 0.0 for v in (x, y, z)]
    las = laspy.LasData(header)
    las.x, las.y, las.z = x, y, z
    las.classification = np.full(len(x), 2, np.uint8)
    las.write(path)


def write_inputs(d: str) -> None:
    """The made-up inputs: 30,000 and 3,000 points of a smooth terrain (CSV, LAS, LAZ; the
    small set with a value column and duplicate points), breaklines, a clip polygon, a water
    polygon (``--flatten``) and a base raster (``--base``)."""
    rng = np.random.default_rng(23)
    n = 30_000
    x, y = rng.uniform(0, 2000, n), rng.uniform(0, 2000, n)
    z = 10 + np.sin(x / 90) * np.cos(y / 70)
    with open(os.path.join(d, "p.csv"), "w") as f:
        f.write("x,y,z\n")
        np.savetxt(f, np.column_stack([x, y, z]), fmt="%.3f", delimiter=",")
    write_las(os.path.join(d, "p.las"), x, y, z)
    # a lake and a bay (empty ground inside the hull): the tiles' shores and certificates
    keep = ((x - 1000) ** 2 + (y - 1000) ** 2 > 400**2) & ~((x > 1300) & (y > 1300))
    with open(os.path.join(d, "h.csv"), "w") as f:
        f.write("x,y,z\n")
        np.savetxt(f, np.column_stack([x, y, z])[keep], fmt="%.3f", delimiter=",")
    write_las(os.path.join(d, "p.laz"), x, y, z)
    m = 3_000
    sx, sy = rng.uniform(0, 500, m), rng.uniform(0, 500, m)
    sx[-100:], sy[-100:] = sx[:100], sy[:100]  # duplicates
    sz = 5 + np.sin(sx / 40) + np.cos(sy / 60)
    v = rng.uniform(0, 1, m)
    with open(os.path.join(d, "s.csv"), "w") as f:
        f.write("x,y,z,v\n")
        np.savetxt(f, np.column_stack([sx, sy, sz, v]), fmt="%.4f", delimiter=",")

    def lines(name, coords, z=True):
        feats = [
            {"type": "Feature", "properties": {},
             "geometry": {"type": "LineString",
                          "coordinates": [[a, b, c] if z else [a, b] for a, b, c in line]}}
            for line in coords
        ]  # fmt: skip
        with open(os.path.join(d, name), "w") as f:
            json.dump({"type": "FeatureCollection", "features": feats}, f)

    lines("hard.geojson", [[(20, 20, 6), (480, 470, 6.5)], [(20, 480, 5), (250, 260, 5.5),
                                                            (480, 30, 6)]])  # fmt: skip
    lines("soft.geojson", [[(100, 30, 5), (110, 470, 5)]])
    lines("flat.geojson", [[(30, 250, 0), (470, 260, 0)]], z=False)
    clip = {"type": "Polygon", "coordinates": [[[10, 10], [490, 15], [470, 490], [20, 470],
                                                 [10, 10]]]}  # fmt: skip
    water = {"type": "Polygon", "coordinates": [[[200, 200], [300, 210], [290, 300], [210, 290],
                                                  [200, 200]]]}  # fmt: skip
    for name, geometry in (("clip.geojson", clip), ("water.geojson", water)):
        with open(os.path.join(d, name), "w") as f:
            json.dump({"type": "FeatureCollection", "features": [
                {"type": "Feature", "properties": {}, "geometry": geometry}]}, f)  # fmt: skip
    write_base(os.path.join(d, "base.tif"))


def write_base(path: str) -> None:
    """A volumes' base raster over the small set: 50 x 50 cells of 10, float32, a nodata hole."""
    import rasterio
    from rasterio.transform import from_origin

    values = np.full((50, 50), 5.5, np.float32)
    values[20:25, 20:25] = -9999
    profile = dict(driver="GTiff", width=50, height=50, count=1, dtype="float32", nodata=-9999)
    with rasterio.open(path, "w", transform=from_origin(0, 500, 10, 10), **profile) as ds:
        ds.write(values, 1)
