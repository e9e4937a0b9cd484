"""tinbuild:tiles -- a folder of lidar (or text, vector) tiles to one DEM per tile and a mosaic,
each tile provably equal to one big TIN over all the files (the command's batch modes)."""

from __future__ import annotations

import glob
import os

from qgis.core import (
    QgsProcessingException,
    QgsProcessingParameterBoolean,
    QgsProcessingParameterEnum,
    QgsProcessingParameterFile,
    QgsProcessingParameterFolderDestination,
    QgsProcessingParameterNumber,
    QgsProcessingParameterRasterDestination,
    QgsProcessingParameterString,
)

from .base import TinbuildAlgorithm, style_of

Number = QgsProcessingParameterNumber
MODES = ("One tile per input file (--each)", "Square tiles of a given size (--tile-size)")


class TilesAlgorithm(TinbuildAlgorithm):
    NAME = "tiles"
    DISPLAY = "DEM tiles and mosaic from a folder of point files (seamless)"
    OPTIONS = {
        "FOLDER": "INPUT",
        "CLASSES": "--classes",
        "MAX_EDGE": "--max-edge",
        "FLATTEN": "--flatten",
        "FLATTEN_Z": "--flatten-z",
        "MODE": "--each",
        "TILE_SIZE": "--tile-size",
        "BUFFER": "--buffer",
        "RESOLUTION": "--res",
        "TAP": "--tap",
        "NODATA": "--nodata",
        "JOBS": "--jobs",
        "OUTPUT_FOLDER": "-o",
        "MOSAIC": "--mosaic",
    }
    HELP = (
        "<p>Turns a collection of point files (LAS/LAZ lidar tiles, or text and vector points) "
        "into one DEM per tile and a mosaic of them, without ever holding the whole collection "
        "in memory.</p>"
        "<p>Each tile reads the points of its core plus a buffer around it, builds their exact "
        "Delaunay TIN and writes only its core: the DEM cells whose centres lie in it. With the "
        "buffer <i>auto</i>, the buffer grows until the tile is <b>certified</b> (by the "
        "empty-circle property) to equal one TIN over all the files, so the tiles meet without "
        "seams, gaps or double cells. A tile that cannot be certified (typically along the "
        "collection's outer border) is written anyway, with a warning in the log.</p>"
        "<p>Water polygons (hydro-flattening) are flat at their level in every tile, as in "
        "one TIN over all the files.</p>"
        "<p>The mosaic is a GDAL virtual raster (.vrt, relative paths) or one Cloud-Optimized "
        "GeoTIFF (.tif) of all the tile DEMs; it is loaded into the project.</p>"
        "<p>Runs the <b>tinbuild</b> command (Processing setting TINBUILD_EXE). Existing tile "
        "DEMs and the mosaic are replaced.</p>"
    )

    def initAlgorithm(self, config=None):
        self.add(
            QgsProcessingParameterFile(
                "FOLDER", "Folder of point files", behavior=QgsProcessingParameterFile.Folder
            ),
            "The folder that holds the tiles (not its subfolders).",
        )
        self.add(
            QgsProcessingParameterString("PATTERN", "File name pattern", defaultValue="*.la[sz]"),
            "Which files of the folder to read (shell wildcards: *.laz, tile_*.csv, ...).",
        )
        self.add(
            QgsProcessingParameterString("CLASSES", "Lidar classes", optional=True),
            "LAS classes to keep, such as 2 (ground) or 2,9; 'all' keeps every point. Empty: "
            "everything but noise (7, 18) and withheld points.",
        )
        self.add(
            QgsProcessingParameterString(
                "MAX_EDGE", "Maximum edge length (length or auto)", optional=True
            ),
            "Drops every triangle with a 2D edge longer than this (lakes and voids become "
            "NODATA). A fixed length tiles exactly; 'auto' is not available for tiles.",
        )
        self.add_flatten_parameters()  # (the water is the one run's in every tile)
        self.add(
            QgsProcessingParameterEnum("MODE", "Tiles", options=list(MODES), defaultValue=0),
            "One tile per input file (its own extent, for collections that are already tiled), "
            "or square tiles of the size below, aligned at its multiples over all the files.",
        )
        self.add(
            Number("TILE_SIZE", "Tile size", Number.Double, defaultValue=1000.0, minValue=0.0),
            "The side of the square tiles, in CRS units (with square tiles only).",
        )
        self.add(
            QgsProcessingParameterString("BUFFER", "Buffer (length or auto)", defaultValue="auto"),
            "How far around its core each tile reads points. auto: grow it until the tile is "
            "certified equal to one TIN over all the files.",
            advanced=True,
        )
        self.add(
            Number("RESOLUTION", "Resolution (cell size)", Number.Double, minValue=0.0),
            "The cell size of the DEMs in CRS units (every tile on one grid).",
        )
        self.add(
            QgsProcessingParameterBoolean("TAP", "Target-aligned pixels", defaultValue=True),
            "Snap the grid to multiples of the resolution.",
        )
        self.add(
            Number("NODATA", "NoData value", Number.Double, defaultValue=-9999.0),
            "The value of cells with no data.",
            advanced=True,
        )
        self.add(
            Number("JOBS", "Parallel jobs", Number.Integer, defaultValue=1, minValue=1),
            "How many tiles to run at a time, each in its own process (one core each).",
        )
        self.add(
            QgsProcessingParameterFolderDestination("OUTPUT_FOLDER", "Tile DEMs folder"),
            "Where the tile DEMs go: NAME.tif per input file, or X_Y.tif (the lower-left corner "
            "of the tile) for square tiles.",
        )
        self.add(
            QgsProcessingParameterRasterDestination("MOSAIC", "Mosaic"),
            "The mosaic of the tile DEMs: .vrt (a GDAL virtual raster) or .tif (a "
            "Cloud-Optimized GeoTIFF).",
        )

    def build(self, parameters, context, feedback, temp):
        folder = self.parameterAsFile(parameters, "FOLDER", context)
        pattern = self.parameterAsString(parameters, "PATTERN", context) or "*"
        inputs = sorted(p for p in glob.glob(os.path.join(folder, pattern)) if os.path.isfile(p))
        if not inputs:
            raise QgsProcessingException(
                f"no file in {folder} matches {pattern} [parameter FOLDER, PATTERN]"
            )
        args = list(inputs)
        classes = self.parameterAsString(parameters, "CLASSES", context).strip()
        if classes:
            args += ["--classes", classes]
        max_edge = self.parameterAsString(parameters, "MAX_EDGE", context).strip()
        if max_edge:
            args += ["--max-edge", max_edge]
        args += self.flatten_arguments(parameters, context, feedback, temp)
        out_folder = self.parameterAsString(parameters, "OUTPUT_FOLDER", context)
        os.makedirs(out_folder, exist_ok=True)
        if self.parameterAsEnum(parameters, "MODE", context) == 0:
            args += ["--each", "-o", os.path.join(out_folder, "{stem}.tif")]
        else:
            size = self.parameterAsDouble(parameters, "TILE_SIZE", context)
            args += ["--tile-size", repr(size), "-o", os.path.join(out_folder, "{tile}.tif")]
        buffer = self.parameterAsString(parameters, "BUFFER", context).strip() or "auto"
        args += ["--buffer", buffer]
        args += ["--res", repr(self.parameterAsDouble(parameters, "RESOLUTION", context))]
        if self.parameterAsBool(parameters, "TAP", context):
            args.append("--tap")
        args += ["--nodata", repr(self.parameterAsDouble(parameters, "NODATA", context))]
        jobs = self.parameterAsInt(parameters, "JOBS", context)
        if jobs > 1:
            args += ["--jobs", str(jobs)]
        mosaic = self.parameterAsOutputLayer(parameters, "MOSAIC", context)
        if not mosaic.lower().endswith((".vrt", ".tif", ".tiff")):
            raise QgsProcessingException(
                f"the mosaic must be a .vrt or a .tif file, not {mosaic} [parameter MOSAIC]"
            )
        self.run_command([*args, "--mosaic", mosaic], context, feedback)
        tiles = sorted(glob.glob(os.path.join(out_folder, "*.tif")))
        feedback.pushInfo(f"{len(tiles)} tile DEM(s) in {out_folder}")
        self.load_with_styles(context, mosaic, [(mosaic, "", "MOSAIC", style_of(mosaic))])
        return {"MOSAIC": mosaic, "OUTPUT_FOLDER": out_folder}
