"""The QGIS plugin: adds the tinbuild Processing provider."""

from __future__ import annotations

from qgis.core import QgsApplication

from .provider import TinbuildProvider


class TinbuildPlugin:
    def __init__(self, iface):
        self.iface = iface
        self.provider = None

    def initProcessing(self):
        self.provider = TinbuildProvider()
        QgsApplication.processingRegistry().addProvider(self.provider)

    def initGui(self):
        self.initProcessing()

    def unload(self):
        if self.provider is not None:
            QgsApplication.processingRegistry().removeProvider(self.provider)
            self.provider = None
