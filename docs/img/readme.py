"""Draw docs/img/tinbuild.png, the README's picture, from what tinbuild writes.

Run from the repository root: ``python docs/img/readme.py``. Left: the TIN of the Meuse survey
(sample_data/meuse.csv, 155 points) with its 1 m contours, as the command writes them into a
GeoPackage; right: a 3 ft DEM of the Autzen lidar's ground returns (sample_data/autzen.laz) with
``--concavity auto``, hillshaded. Both are written with ``tinbuild.run`` into a temporary folder
exactly as the command writes them, then read back.
"""

import os
import tempfile

import matplotlib

matplotlib.use("Agg")
import fiona  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import rasterio  # noqa: E402
from matplotlib.collections import LineCollection, PolyCollection  # noqa: E402
from matplotlib.colors import LightSource  # noqa: E402

import tinbuild  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
DATA = os.path.join(HERE, "..", "..", "sample_data")
OUT = os.path.join(HERE, "tinbuild.png")


def meuse_tin(folder):
    path = os.path.join(folder, "meuse.gpkg")
    tinbuild.run(tinbuild.Job(inputs=[os.path.join(DATA, "meuse.csv")], outputs=[path],
                              contours=1, concavity="auto"))  # fmt: skip
    with fiona.open(path, layer="triangles") as src:
        tris = [(np.array(f.geometry["coordinates"][0])[:3, :2], f.properties["z_mean"])
                for f in src]  # fmt: skip
    with fiona.open(path, layer="contours") as src:
        lines = [np.array(f.geometry["coordinates"])[:, :2] for f in src]
    return tris, lines


def autzen_dem(folder):
    path = os.path.join(folder, "autzen.tif")
    tinbuild.run(tinbuild.Job(inputs=[os.path.join(DATA, "autzen.laz")], classes=[2], res=3,
                              concavity="auto", outputs=[path]))  # fmt: skip
    with rasterio.open(path) as src:
        return src.read(1, masked=True), src.bounds


def main():
    with tempfile.TemporaryDirectory() as folder:
        tris, lines = meuse_tin(folder)
        z, bounds = autzen_dem(folder)
    fig, (left, right) = plt.subplots(1, 2, figsize=(9.0, 3.6), layout="constrained",
                                      gridspec_kw={"width_ratios": [1.0, 1.9]})  # fmt: skip
    values = np.array([v for _, v in tris])
    left.add_collection(PolyCollection([t for t, _ in tris], array=values, cmap="terrain",
                                       edgecolors="0.25", linewidths=0.3))  # fmt: skip
    left.add_collection(LineCollection(lines, colors="k", linewidths=0.6))
    left.autoscale()
    left.set_aspect("equal")
    left.set_title("TIN and 1 m contours (Meuse survey)", fontsize=9)
    shade = LightSource(azdeg=315, altdeg=45)
    filled = z.filled(float(z.min()))
    rgb = shade.shade(filled, cmap=plt.get_cmap("terrain"), vert_exag=3, blend_mode="overlay")
    rgb[z.mask] = (0.85, 0.85, 0.85, 1.0)
    right.imshow(rgb, extent=(bounds.left, bounds.right, bounds.bottom, bounds.top))
    right.set_title("3 ft DEM of lidar ground returns, --concavity auto (Autzen)", fontsize=9)
    for ax in (left, right):
        ax.set_xticks([])
        ax.set_yticks([])
    fig.savefig(OUT, dpi=100)


if __name__ == "__main__":
    main()
