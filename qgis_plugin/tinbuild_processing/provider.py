"""The tinbuild Processing provider: ``tinbuild:tin`` and ``tinbuild:dem``."""

from __future__ import annotations

from qgis.core import QgsProcessingProvider
from qgis.PyQt.QtGui import QIcon

from . import runner
from .base import ICON, SETTING, executable_setting
from .dem import DemAlgorithm
from .tiles import TilesAlgorithm
from .tin import TinAlgorithm

#: Providers registered and not yet unloaded. The registry holds only the C++ object: without
#: a Python reference, a provider added as ``addProvider(TinbuildProvider())`` loses its Python
#: half (its algorithms) at the next garbage collection.
_ALIVE: list = []


class TinbuildProvider(QgsProcessingProvider):
    """Registering it is all a script needs:
    ``QgsApplication.processingRegistry().addProvider(TinbuildProvider())``."""

    def __init__(self):
        super().__init__()
        _ALIVE.append(self)

    def id(self):
        return "tinbuild"

    def name(self):
        return "tinbuild"

    def longName(self):
        return "tinbuild: exact Delaunay TINs and DEMs, with breaklines"

    def icon(self):
        return QIcon(ICON)

    def svgIconPath(self):
        return ICON

    def load(self):
        try:
            from processing.core.ProcessingConfig import ProcessingConfig, Setting
        except ImportError:  # no Processing plugin: the setting is read from QgsSettings
            ProcessingConfig = None
        if ProcessingConfig is not None:
            ProcessingConfig.settingIcons[self.name()] = self.icon()
            ProcessingConfig.addSetting(
                Setting(
                    self.name(),
                    SETTING,
                    "tinbuild executable (empty: tinbuild on PATH)",
                    "",
                    valuetype=Setting.FILE,
                )
            )
            ProcessingConfig.readSettings()
        self.refreshAlgorithms()
        return True

    def unload(self):
        if self in _ALIVE:
            _ALIVE.remove(self)
        try:
            from processing.core.ProcessingConfig import ProcessingConfig
        except ImportError:
            return
        if SETTING in ProcessingConfig.settings:
            ProcessingConfig.removeSetting(SETTING)

    def loadAlgorithms(self):
        options = command_options()
        self.addAlgorithm(TinAlgorithm(options))
        self.addAlgorithm(DemAlgorithm(options))
        if "--each" in options and "--mosaic" in options:  # a command with the batch modes
            self.addAlgorithm(TilesAlgorithm(options))

    # The formats the command writes, so that Processing offers only those.
    def supportedOutputRasterLayerExtensions(self):
        return ["tif", "tiff", "asc"]

    def supportedOutputVectorLayerExtensions(self):
        return ["gpkg", "shp", "geojson", "fgb"]

    def defaultRasterFileExtension(self):
        return "tif"

    def defaultVectorFileExtension(self, hasGeometry=True):
        return "gpkg"


def command_options() -> dict[str, str]:
    """The command's options (from its ``--help``, asked once per executable); ``{}`` when it
    cannot be found (the algorithms then say so when run)."""
    try:
        return runner.command_options(runner.find_executable(executable_setting()))
    except runner.CommandError:
        return {}
