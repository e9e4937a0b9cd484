"""Draw docs/img/max_edge_vs_concavity.png: --max-edge and --concavity on real lidar with water.

Run from the repository root: ``python docs/img/max_edge_vs_concavity.py``. The two DEMs are
those of the README's example (tests/data/autzen_trim.laz, PDAL's sample around Autzen Stadium,
Eugene, Oregon; ground returns, which here include the few returns from the Willamette river),
written to a temporary folder with ``tinbuild.run`` exactly as the command writes them.
"""

import os
import tempfile

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import rasterio  # noqa: E402
from matplotlib.colors import LightSource  # noqa: E402

import tinbuild  # noqa: E402

LAS = os.path.join("tests", "data", "autzen_trim.laz")
LENGTH = 30.0  # feet: the data is in Oregon Lambert (international feet)
OUT = os.path.join("docs", "img", "max_edge_vs_concavity.png")


def dem(folder, option):
    path = os.path.join(folder, f"{option}.tif")
    tinbuild.run(tinbuild.Job(inputs=[LAS], classes=[2], outputs=[path], res=3, **{option: LENGTH}))
    with rasterio.open(path) as src:
        return src.read(1, masked=True), src.bounds


def main():
    with tempfile.TemporaryDirectory() as folder:
        panels = [(option, *dem(folder, option)) for option in ("max_edge", "concavity")]
    fig, axes = plt.subplots(1, 2, figsize=(9.0, 2.9), layout="constrained")
    shade = LightSource(azdeg=315, altdeg=45)
    for ax, (option, z, b) in zip(axes, panels, strict=True):
        filled = z.filled(float(z.min()))
        rgb = shade.shade(filled, cmap=plt.cm.terrain, vert_exag=2, blend_mode="soft",
                          vmin=402.0, vmax=438.0)  # fmt: skip
        rgb[z.mask] = (0.82, 0.82, 0.82, 1.0)
        ax.imshow(rgb, extent=(b.left, b.right, b.bottom, b.top), interpolation="nearest")
        holes = int(z.mask.sum())
        ax.set_title(f"--{option.replace('_', '-')} {LENGTH:g}   ({holes:,} nodata cells)",
                     fontsize=10, family="monospace")  # fmt: skip
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle("Autzen lidar, ground returns, 3 ft DEM: the Willamette river (top) has few "
                 "returns; grey is nodata", fontsize=9)  # fmt: skip
    fig.savefig(OUT, dpi=90)
    from PIL import Image  # a palette PNG: a third of the size, no visible difference

    Image.open(OUT).convert("RGB").quantize(colors=128).save(OUT, optimize=True)
    print(OUT, os.path.getsize(OUT), "bytes")


if __name__ == "__main__":
    np.seterr(invalid="ignore")
    main()
