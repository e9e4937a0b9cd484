"""Draw the README's QGIS pictures headless: the algorithm dialogs and the styled results.

Run from the repository root with QGIS's Python (the tinbuild command on PATH, or named by
``TINBUILD_EXE``)::

    QT_QPA_PLATFORM=offscreen TINBUILD_EXE=$PWD/.venv/bin/tinbuild \\
        /usr/bin/python3 qgis_plugin/screenshots.py docs/img

It writes ``qgis_dem_dialog.png``, ``qgis_tin_dialog.png`` and ``qgis_result.png`` there. The
results come from the algorithms themselves (``runAndLoadResults``, as the toolbox runs them),
drawn with the styles the plugin applied.
"""

import os
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, "/usr/share/qgis/python/plugins")  # the Processing plugin (Debian's path)

import qgis.utils  # noqa: E402
from qgis.core import (  # noqa: E402
    QgsApplication,
    QgsMapRendererParallelJob,
    QgsMapSettings,
    QgsProject,
)
from qgis.gui import QgsMapCanvas, QgsMessageBar  # noqa: E402
from qgis.PyQt.QtCore import QSize  # noqa: E402
from qgis.PyQt.QtGui import QColor, QImage, QPainter  # noqa: E402
from qgis.PyQt.QtWidgets import QMainWindow  # noqa: E402

app = QgsApplication([], True)
app.initQgis()


class Iface:
    """Just enough of QGIS's main window for Processing's dialogs."""

    def __init__(self):
        self.window = QMainWindow()
        self.canvas = QgsMapCanvas(self.window)
        self.bar = QgsMessageBar()

    def mainWindow(self):
        return self.window

    def mapCanvas(self):
        return self.canvas

    def messageBar(self):
        return self.bar

    def __getattr__(self, name):
        return lambda *args, **kwargs: None


qgis.utils.iface = Iface()  # before Processing imports it

from processing.core.Processing import Processing  # noqa: E402

Processing.initialize()
import processing  # noqa: E402
from processing.gui.AlgorithmDialog import AlgorithmDialog  # noqa: E402

from tinbuild_processing.provider import TinbuildProvider  # noqa: E402

MEUSE = "sample_data/meuse.csv"


def dialog(algorithm, parameters, path, size=(900, 760)):
    alg = QgsApplication.processingRegistry().createAlgorithmById(algorithm)
    dlg = AlgorithmDialog(alg, False, None)
    dlg.setParameters(parameters)
    dlg.resize(*size)
    dlg.show()
    for _ in range(30):
        app.processEvents()
    dlg.grab().save(path)
    dlg.close()


def render(layers, extent, size):
    settings = QgsMapSettings()
    settings.setLayers(layers)  # the first on top
    settings.setDestinationCrs(layers[0].crs())
    settings.setExtent(extent)
    settings.setOutputSize(QSize(*size))
    settings.setBackgroundColor(QColor("white"))
    job = QgsMapRendererParallelJob(settings)
    job.start()
    job.waitForFinished()
    return job.renderedImage()


def result(folder, path):
    """The DEM (its elevation ramp over its hillshade, with contours) beside the TIN triangles
    (graduated on z_mean), as the algorithms loaded them."""
    processing.runAndLoadResults("tinbuild:dem", {
        "INPUT": MEUSE, "Z_FIELD": "elev", "RESOLUTION": 5, "MAX_EDGE": "auto", "DERIVED": [2],
        "OUTPUT": os.path.join(folder, "meuse_dem.tif")})  # fmt: skip
    processing.runAndLoadResults("tinbuild:tin", {
        "INPUT": MEUSE, "Z_FIELD": "elev", "MAX_EDGE": "auto", "CONTOUR_INTERVAL": 0.5,
        "OUTPUT": os.path.join(folder, "meuse_tin.gpkg")})  # fmt: skip
    layers = {layer.name(): layer for layer in QgsProject.instance().mapLayers().values()}
    dem, shade = layers["DEM"], layers["DEM hillshade"]
    dem.renderer().setOpacity(0.6)
    extent = dem.extent()
    extent.scale(1.04)
    size = (420, int(420 * extent.height() / extent.width()))
    left = render([layers["TIN contours"], dem, shade], extent, size)
    right = render([layers["TIN triangles"]], extent, size)
    image = QImage(size[0] * 2 + 10, size[1], QImage.Format_ARGB32)
    image.fill(QColor("white"))
    painter = QPainter(image)
    painter.drawImage(0, 0, left)
    painter.drawImage(size[0] + 10, 0, right)
    painter.end()
    image.save(path)


def shrink(path):
    """256 colours (PIL, where QGIS's Python has it): a third of the size, the same look."""
    try:
        from PIL import Image
    except ImportError:
        return
    with Image.open(path) as image:
        small = image.convert("RGB").quantize(256, method=Image.Quantize.MEDIANCUT)
    small.save(path, optimize=True)


def main(out):
    os.makedirs(out, exist_ok=True)
    QgsApplication.processingRegistry().addProvider(TinbuildProvider())
    dialog("tinbuild:dem", {"INPUT": MEUSE, "Z_FIELD": "elev", "RESOLUTION": 5,
                            "MAX_EDGE": "auto", "DERIVED": [0, 2]},
           os.path.join(out, "qgis_dem_dialog.png"))  # fmt: skip
    dialog("tinbuild:tin", {"INPUT": MEUSE, "Z_FIELD": "elev", "MAX_EDGE": "auto",
                            "CONTOUR_INTERVAL": 0.5},
           os.path.join(out, "qgis_tin_dialog.png"))  # fmt: skip
    with tempfile.TemporaryDirectory() as folder:
        result(folder, os.path.join(out, "qgis_result.png"))
        QgsProject.instance().removeAllMapLayers()
    for name in ("qgis_dem_dialog.png", "qgis_tin_dialog.png", "qgis_result.png"):
        shrink(os.path.join(out, name))


main(sys.argv[1] if len(sys.argv) > 1 else "docs/img")
app.exitQgis()
