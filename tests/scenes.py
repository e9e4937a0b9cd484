"""Test scenes that the run(Job) tests and the command-line tests of the same features share:
point files (a plane in UTM, a ridge) and breakline files, written as a user would have them."""

from __future__ import annotations

import math
import os

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SAMPLE = os.path.join(REPO, "sample_data")
MEUSE = os.path.join(SAMPLE, "meuse.csv")


def write_csv(path, xyz):
    """x,y,z rows with every float's shortest repr (read back bit for bit)."""
    with open(path, "w") as fh:
        fh.write("x,y,z\n")
        for x, y, z in xyz:
            fh.write(f"{float(x)!r},{float(y)!r},{float(z)!r}\n")


# --- the plane z = A x + B y + C over random points; EPSG:32631 (UTM 31N) coordinates ---------

A, B, C = 0.2, -0.1, 50.0
X0, Y0 = 500_000.0, 5_700_000.0
PLANE_CRS = "EPSG:32631"
SLOPE_DEG = math.degrees(math.atan(math.hypot(A, B)))
# steepest descent is (-A, -B); aspect is degrees clockwise from north (+y)
ASPECT = math.degrees(math.atan2(-A, -B)) % 360.0
AREA_FACTOR = math.sqrt(1.0 + A * A + B * B)  # area_3d / area_2d on the plane


def plane_points(n=400, seed=7):
    rng = np.random.default_rng(seed)
    x = X0 + np.round(rng.uniform(0.0, 100.0, n), 3)
    y = Y0 + np.round(rng.uniform(0.0, 100.0, n), 3)
    z = A * (x - X0) + B * (y - Y0) + C
    return np.column_stack([x, y, z])


def make_plane(folder) -> dict:
    """plane.csv in ``folder`` and what is known of its TIN (scipy's convex hull, Euler)."""
    from scipy import spatial

    xyz = plane_points()
    csv = folder / "plane.csv"
    write_csv(csv, xyz)
    hull = spatial.ConvexHull(xyz[:, :2])
    return {
        "folder": folder,
        "csv": str(csv),
        "xyz": xyz,
        "hull_area": hull.volume,
        "n_hull": len(hull.vertices),
        # Euler for a triangulated convex polygon with all points used: T = 2n - 2 - h
        "n_triangles": 2 * len(xyz) - 2 - len(hull.vertices),
    }


# --- a ridge along x = 50.5 and breakline files ----------------------------------------------

RIDGE_CRS = "EPSG:25832"


def write_lines(path, lines, crs=RIDGE_CRS, z=True):
    import fiona
    import shapely

    gtype = "3D LineString" if z else "LineString"
    schema = {"geometry": gtype, "properties": {"name": "str"}}
    with fiona.open(path, "w", driver="GPKG", schema=schema, crs=crs) as dst:
        for i, line in enumerate(lines):
            geom = shapely.LineString(line if z else [p[:2] for p in line])
            dst.write({"geometry": shapely.geometry.mapping(geom), "properties": {"name": str(i)}})


def ridge(x):
    return 10.0 - 0.1 * np.abs(x - 50.5)


def make_ridge(folder):
    """pts.csv (1,504 points on the ridge surface) and ridge.gpkg (the crest line, z = 10)."""
    rng = np.random.default_rng(4)
    xy = rng.random((1500, 2)) * 100
    xy = np.vstack([xy, [[0, 0], [100, 0], [0, 100], [100, 100]]])
    xyz = np.column_stack([xy, ridge(xy[:, 0])])
    write_csv(folder / "pts.csv", xyz)
    # the ridge line along x = 50.5 at z = 10, from one edge of the data to the other
    ys = np.linspace(0.0, 100.0, 11)
    write_lines(folder / "ridge.gpkg", [[(50.5, y, 10.0) for y in ys]])
    return folder


def make_slope_csv(path, n=300, seed=3):
    """pts.csv: ``n`` points of the plane 0.3 x - 0.2 y + 40 over 90 m x 60 m in UTM, 3 decimals."""
    rng = np.random.default_rng(seed)
    x = 500_000 + np.round(rng.uniform(0, 90, n), 3)
    y = 5_700_000 + np.round(rng.uniform(0, 60, n), 3)
    z = 0.3 * (x - 500_000) - 0.2 * (y - 5_700_000) + 40
    np.savetxt(path, np.column_stack([x, y, z]), fmt="%.3f", delimiter=",", header="x,y,z",
               comments="")  # fmt: skip
    return path
