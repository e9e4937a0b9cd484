"""tinbuild for QGIS: a Processing provider (``tinbuild:tin``, ``tinbuild:dem``) that runs the
``tinbuild`` command.

Nothing here imports ``qgis`` at module level, so ``tinbuild_processing.runner`` can be used (and
tested) without QGIS.
"""


def classFactory(iface):
    from .plugin import TinbuildPlugin

    return TinbuildPlugin(iface)
