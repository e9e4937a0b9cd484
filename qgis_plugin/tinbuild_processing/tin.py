"""tinbuild:tin -- points (and breaklines) to an exact Delaunay TIN, with contour lines."""

from __future__ import annotations

import os

from qgis.core import (
    QgsProcessing,
    QgsProcessingException,
    QgsProcessingOutputVectorLayer,
    QgsProcessingParameterNumber,
    QgsProcessingParameterVectorDestination,
)

from .base import TinbuildAlgorithm, sibling, style_of

#: The layers of a GeoPackage TIN, with the output that names each.
GPKG_LAYERS = (("TRIANGLES", "triangles"), ("NODES", "nodes"), ("EDGES", "edges"), ("HULL", "hull"))


class TinAlgorithm(TinbuildAlgorithm):
    NAME = "tin"
    DISPLAY = "TIN from points (exact Delaunay, breaklines, contours)"
    OPTIONS = {
        **TinbuildAlgorithm.OPTIONS,
        "CONTOUR_INTERVAL": "--contours",
        "CONTOUR_BASE": "--contour-base",
    }
    HELP = (
        "<p>Builds the exact Delaunay TIN of scattered elevation points (the scan-line sweep on "
        "exact geometric predicates) and writes it as a GeoPackage with the layers "
        "<i>triangles</i>, <i>nodes</i>, <i>edges</i> and <i>hull</i> (or a shapefile, GeoJSON "
        "or FlatGeobuf of the triangles).</p>"
        "<p>The triangles carry id, z_min, z_max, z_mean, area_2d, area_3d, slope_deg, "
        "slope_pct, aspect (degrees clockwise from north, -1 where flat), max_edge and the ids "
        "of their neighbours; the edges carry their <i>constraint</i>: none, hard or soft.</p>"
        "<p>Breaklines are honoured exactly: the TIN is the constrained Delaunay triangulation, "
        "each segment a chain of TIN edges; crossing lines are split at their crossing point.</p>"
        "<p>With a contour interval, contour lines are traced on the TIN's triangles (a layer "
        "<i>contours</i>; NAME_contours next to a single-layer output).</p>"
        "<p>Runs the <b>tinbuild</b> command (Processing setting TINBUILD_EXE). The output is "
        "replaced if it exists, with its QGIS styles (inside a GeoPackage; a .qml next to "
        "other formats).</p>"
    )

    def initAlgorithm(self, config=None):
        self.add_point_parameters()
        self.add(
            QgsProcessingParameterNumber(
                "CONTOUR_INTERVAL",
                "Contour interval",
                QgsProcessingParameterNumber.Double,
                optional=True,
                minValue=0.0,
            ),
            "Trace contours every INTERVAL of z, at every level BASE + k x INTERVAL between the "
            "lowest and the highest kept vertex. Empty: no contours.",
        )
        self.add(
            QgsProcessingParameterNumber(
                "CONTOUR_BASE",
                "Contour base",
                QgsProcessingParameterNumber.Double,
                defaultValue=0.0,
            ),
            "The level that the others are whole intervals away from (default 0).",
            advanced=True,
        )
        self.add_crs_parameter()
        output = QgsProcessingParameterVectorDestination(
            "OUTPUT", "TIN", QgsProcessing.TypeVectorPolygon
        )
        output.setSupportsNonFileBasedOutput(False)
        self.add(output, "The TIN file: .gpkg (all layers), .shp, .geojson or .fgb (triangles).")
        for name, layer in (*GPKG_LAYERS, ("CONTOURS", "contours")):
            self.addOutput(QgsProcessingOutputVectorLayer(name, f"TIN {layer}"))

    def build(self, parameters, context, feedback, temp):
        args = self.point_arguments(parameters, context, feedback, temp)
        contours = parameters.get("CONTOUR_INTERVAL") is not None
        if contours:
            interval = self.parameterAsDouble(parameters, "CONTOUR_INTERVAL", context)
            base = self.parameterAsDouble(parameters, "CONTOUR_BASE", context)
            args += ["--contours", repr(interval), "--contour-base", repr(base)]
        out = self.parameterAsOutputLayer(parameters, "OUTPUT", context)
        if out.startswith(("ogr:", "memory:", "postgres:")):
            raise QgsProcessingException(f"OUTPUT must be a file (.gpkg .shp .geojson .fgb): {out}")
        self.run_command([*args, "-o", out], context, feedback)

        results = {"OUTPUT": out}
        if os.path.splitext(out)[1].lower() == ".gpkg":
            for name, layer in GPKG_LAYERS:
                results[name] = f"{out}|layername={layer}"
            if contours:
                results["CONTOURS"] = f"{out}|layername=contours"
        else:
            results["TRIANGLES"] = out
            if contours:
                results["CONTOURS"] = sibling(out, "contours")
        load = [(results["TRIANGLES"], "triangles", "OUTPUT", style_of(out))]
        if contours:
            load.append((results["CONTOURS"], "contours", "CONTOURS", ""))
        self.load_with_styles(context, out, load)
        return results
