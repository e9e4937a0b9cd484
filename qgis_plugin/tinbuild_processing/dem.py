"""tinbuild:dem -- points (and breaklines) to a DEM through their exact TIN, with slope, aspect
and hillshade rasters computed from the TIN's triangles."""

from __future__ import annotations

import os

from qgis.core import (
    QgsCoordinateReferenceSystem,
    QgsProcessingOutputRasterLayer,
    QgsProcessingParameterBoolean,
    QgsProcessingParameterEnum,
    QgsProcessingParameterExtent,
    QgsProcessingParameterNumber,
    QgsProcessingParameterRasterDestination,
    QgsVectorLayer,
)

from .base import TinbuildAlgorithm, existing_file, sibling, style_of

DERIVED = ("slope", "aspect", "hillshade")
Number = QgsProcessingParameterNumber


class DemAlgorithm(TinbuildAlgorithm):
    NAME = "dem"
    DISPLAY = "DEM from points (through the exact TIN)"
    OPTIONS = {
        **TinbuildAlgorithm.OPTIONS,
        "RESOLUTION": "--res",
        "EXTENT": "--bounds",
        "TAP": "--tap",
        "NODATA": "--nodata",
        "DERIVED": "--also",
        "Z_FACTOR": "--z-factor",
        "AZIMUTH": "--azimuth",
        "ALTITUDE": "--altitude",
    }
    HELP = (
        "<p>Builds the exact Delaunay TIN of the points (and breaklines) and writes it as a DEM "
        "(GeoTIFF or ESRI ASCII grid).</p>"
        "<p>DEMs are pixel-is-area: a cell is a rectangle of the resolution, the extent is the "
        "outer edges of the cells, and each cell holds the TIN's plane at the cell centre "
        "(linear interpolation inside the triangle that contains it). A cell whose centre lies "
        "outside the TIN, or in triangles removed by the maximum edge length or the concavity, "
        "gets NODATA.</p>"
        "<p>Slope, aspect and hillshade are computed from the TIN itself: each triangle is a "
        "plane, so they have data in exactly the DEM's data cells (no lost edge pixel), as "
        "gdaldem defines them (degrees; aspect clockwise from north, nodata where flat; "
        "hillshade 1-255). They are written next to the DEM: NAME_slope.tif, ...</p>"
        "<p>Runs the <b>tinbuild</b> command (Processing setting TINBUILD_EXE). The output is "
        "replaced if it exists, with a QGIS style (.qml, an elevation colour ramp) next to "
        "it.</p>"
    )

    def initAlgorithm(self, config=None):
        self.add_point_parameters()
        self.add(
            Number(
                "RESOLUTION", "Resolution (cell size)", Number.Double, optional=True, minValue=0.0
            ),
            "The cell size in CRS units. Empty: derived from the point spacing, about one point "
            "per cell, rounded down to 1, 2 or 5 x 10^k.",
        )
        self.add(
            QgsProcessingParameterExtent("EXTENT", "Extent", optional=True),
            "The extent of the grid (outer cell edges). Empty: the extent of the data.",
        )
        self.add(
            QgsProcessingParameterBoolean("TAP", "Target-aligned pixels", defaultValue=False),
            "Snap the extent outwards to multiples of the resolution, so that tiles made in "
            "separate runs line up.",
        )
        self.add(
            Number("NODATA", "NoData value", Number.Double, defaultValue=-9999.0),
            "The value of cells with no data.",
        )
        self.add(
            QgsProcessingParameterEnum(
                "DERIVED", "Also write", options=list(DERIVED), allowMultiple=True, optional=True
            ),
            "Slope (degrees), aspect (degrees clockwise from north) and hillshade (1-255) "
            "rasters next to the DEM, on its grid, from the planes of the TIN's triangles.",
        )
        for name, label, default, help_text in (
            (
                "Z_FACTOR",
                "Z factor (slope, hillshade)",
                1.0,
                "Vertical exaggeration, as gdaldem -z: the elevations are multiplied by it for the "
                "slope and the hillshade.",
            ),
            (
                "AZIMUTH",
                "Hillshade: azimuth of the light",
                315.0,
                "The sun's direction, degrees clockwise from north (315: from the north-west).",
            ),
            (
                "ALTITUDE",
                "Hillshade: altitude of the light",
                45.0,
                "The sun's height above the horizon, degrees (0-90).",
            ),
        ):
            self.add(Number(name, label, Number.Double, defaultValue=default), help_text, True)
        self.add_crs_parameter()
        self.add(
            QgsProcessingParameterRasterDestination("OUTPUT", "DEM"),
            "The DEM file: .tif (GeoTIFF) or .asc (ESRI ASCII grid).",
        )
        for name in DERIVED:
            self.addOutput(QgsProcessingOutputRasterLayer(name.upper(), f"DEM {name}"))

    def build(self, parameters, context, feedback, temp):
        args = self.point_arguments(parameters, context, feedback, temp)
        if parameters.get("RESOLUTION") is not None:
            args += ["--res", repr(self.parameterAsDouble(parameters, "RESOLUTION", context))]
        if parameters.get("EXTENT") not in (None, ""):
            rect = self.parameterAsExtent(
                parameters, "EXTENT", context, self.points_crs(parameters, context)
            )
            args += ["--bounds"] + [
                repr(v)
                for v in (rect.xMinimum(), rect.yMinimum(), rect.xMaximum(), rect.yMaximum())
            ]
        if self.parameterAsBool(parameters, "TAP", context):
            args.append("--tap")
        if parameters.get("NODATA") is not None:
            args += ["--nodata", repr(self.parameterAsDouble(parameters, "NODATA", context))]
        derived = []  # (parameterAsEnums gives [0], slope, for an optional enum left empty)
        if parameters.get("DERIVED") not in (None, "", []):
            derived = [DERIVED[i] for i in self.parameterAsEnums(parameters, "DERIVED", context)]
        if derived:
            args += ["--also", ",".join(derived)]
        sun = {
            "Z_FACTOR": {"slope", "hillshade"},
            "AZIMUTH": {"hillshade"},
            "ALTITUDE": {"hillshade"},
        }
        for name, uses in sun.items():
            if uses & set(derived) and parameters.get(name) is not None:
                value = self.parameterAsDouble(parameters, name, context)
                args += [self.OPTIONS[name], repr(value)]
        out = self.parameterAsOutputLayer(parameters, "OUTPUT", context)
        self.run_command([*args, "-o", out], context, feedback)

        results = {"OUTPUT": out}
        load = [(out, "", "OUTPUT", style_of(out))]
        for name in derived:
            results[name.upper()] = sibling(out, name)
            load.append((results[name.upper()], name, name.upper(), style_of(sibling(out, name))))
        self.load_with_styles(context, out, load)
        return results

    def points_crs(self, parameters, context) -> QgsCoordinateReferenceSystem:
        """The CRS the grid is in (the EXTENT is transformed to it): the CRS parameter, the
        layer's, or a file's (its own, or a .prj next to it). Invalid when none is known: the
        EXTENT is then taken as it is."""
        crs = self.parameterAsCrs(parameters, "CRS", context)
        if parameters.get("CRS") is not None and crs.isValid():
            return crs
        path = existing_file(parameters.get("INPUT"))
        if path is None:
            source = self.parameterAsSource(parameters, "INPUT", context)
            return source.sourceCrs() if source is not None else QgsCoordinateReferenceSystem()
        prj = os.path.splitext(path)[0] + ".prj"
        if os.path.isfile(prj):
            with open(prj, encoding="utf-8", errors="replace") as f:
                crs = QgsCoordinateReferenceSystem.fromWkt(f.read())
            if crs.isValid():
                return crs
        layer = QgsVectorLayer(path, "points", "ogr")
        return layer.crs() if layer.isValid() else QgsCoordinateReferenceSystem()
