"""The ``tinbuild`` command: points in, TIN (shapefile, GeoPackage, ...) or DEM (GeoTIFF) out.

An adapter over the pipeline: it parses the options into a :class:`tinbuild.Job`, calls
:func:`tinbuild.run` (with Ctrl-C / SIGTERM turned into its ``cancel``, and standard input read
here), draws the progress, prints the report, and turns the typed errors into one-line messages
and exit codes (2 for a :class:`~tinbuild.errors.ParameterError`, named by its option).

Nothing heavy is imported at module level: ``tinbuild --help`` must not load numba, numpy's
friends or the GDAL bindings (fiona, rasterio, pyogrio, laspy, pyproj, shapely).
"""

from __future__ import annotations

import atexit
import contextlib
import logging
import os
import signal
import sys
import threading
import time
import warnings

import click

from tinbuild import __version__
from tinbuild.cli import options as opt
from tinbuild.errors import Cancelled, InputError, OutputError, ParameterError, TinbuildError

log = logging.getLogger("tinbuild")

#: Library modules whose own exception classes are turned into one-line errors too, as a safety
#: net under the typed errors that tinbuild's readers and writers raise.
_LIBRARY_ERROR_MODULES = {"fiona", "rasterio", "pyogrio", "laspy", "pyproj", "shapely"}


#: tinbuild._jit.NOTICE (not imported: it imports numba): "compiling tinbuild's kernels once",
#: shown unless -q, not a warning; and tinbuild.pipeline.SUMMARY (26): a result the run was
#: asked for (the volumes), shown unless -q.
_NOTICE = 25


class _ClickEchoHandler(logging.Handler):
    """Log records to standard error through click (so CliRunner captures them too).

    Warnings are also collected for the ``--report``, even when ``-q`` hides them.
    """

    def __init__(self, display_level: int):
        super().__init__(logging.NOTSET)
        self.display_level = display_level
        self.warnings: list[str] = []
        self.break_line = None  # ends an open progress line before a message (--progress)

    def emit(self, record):
        try:
            msg = record.getMessage()
            if record.levelno == logging.WARNING:
                self.warnings.append(msg)
            notice = _NOTICE <= record.levelno < logging.WARNING
            notice = notice and self.display_level <= logging.WARNING
            if record.levelno < self.display_level and not notice:
                return
            if record.levelno >= logging.WARNING:
                prefix = "Warning: " if record.levelno < logging.ERROR else "Error: "
                msg = prefix + msg
            if self.break_line is not None:
                self.break_line()
            click.echo(msg, err=True)
        except Exception:  # pragma: no cover - logging must never raise
            self.handleError(record)


def _setup_logging(quiet: bool, verbose: int) -> tuple[_ClickEchoHandler, tuple[int, bool]]:
    if quiet:
        level = logging.ERROR
    elif verbose >= 2:
        level = logging.DEBUG
    elif verbose == 1:
        level = logging.INFO
    else:
        level = logging.WARNING
    handler = _ClickEchoHandler(level)
    old = (log.level, log.propagate)
    log.addHandler(handler)
    log.setLevel(min(level, _NOTICE))
    log.propagate = False  # our handler is the only one that prints
    return handler, old


_PACKAGE_DIR = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _show_warning(message, category, filename, lineno, file=None, line=None):
    """Python warnings during a run: tinbuild's own become "Warning: ..." lines on stderr (and
    in the report); other libraries' go to the -vv debug output."""
    text = " ".join(str(message).split())
    if os.path.abspath(filename).startswith(_PACKAGE_DIR + os.sep):
        log.warning("%s", text)
    else:
        log.debug("%s (%s:%s): %s", category.__name__, filename, lineno, text)


def _one_line(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.filename is not None and exc.strerror:
        msg = f"{exc.strerror}: {exc.filename}"
    elif isinstance(exc, TinbuildError):
        msg = exc.render(flag)
    else:
        msg = str(exc) or type(exc).__name__
    return " ".join(msg.split())


def _already(written: list[str]) -> str:
    """Tail of an error message when earlier outputs of the run are already complete."""
    return f" (already written, complete: {', '.join(written)})" if written else ""


def _is_library_error(exc: BaseException) -> bool:
    return type(exc).__module__.split(".")[0] in _LIBRARY_ERROR_MODULES


class _InterruptGuard:
    """Ctrl-C (SIGINT) and SIGTERM: the run stops within about a second, whatever it is doing.

    The run works in a thread of its own (:meth:`supervise`) while the main thread waits and
    receives the signals (Python runs signal handlers in the main thread only, and a numba
    kernel or a GDAL call cannot be interrupted). The first signal asks the run to stop at its
    next check point (between steps, and between the chunks a writer reports), where
    :class:`~tinbuild.errors.Cancelled` unwinds the atomic writers cleanly. If the run has not
    stopped :attr:`GRACE_S` later (it is inside a long kernel, a GDAL copy, a GeoPackage page),
    or at a second signal, the main thread abandons it (:func:`tinbuild.pipeline.run_abandonable`:
    it waits for a commit in progress, refuses later ones and removes every temporary file of
    the run) and the process ends at once. SIGTERM (batch schedulers, ``timeout``) is treated
    like Ctrl-C; the exit status is 128 + the signal number (130, 143). A signal that was
    ignored when we started (SIGINT of a background job) stays ignored.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)
    #: Seconds the run has to reach a check point after the first signal before it is abandoned.
    GRACE_S = 1.0
    #: Keep the handlers until the process exits, and end the process at once when the run is
    #: abandoned (the console command; tests in-process restore them and get an exit code): a
    #: signal after the run's last check only records itself, the process never dies by it.
    keep_until_exit = False

    def __init__(self):
        self.pending = False
        self.immediate = False
        self.finished = False
        self.signum = signal.SIGINT
        self.deadline = None  # when the run is abandoned (monotonic seconds)
        self.supervising = False  # the run works in a thread of its own (supervise)
        self._old = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in self.SIGNALS:
                old = signal.getsignal(sig)
                if old is not signal.SIG_IGN:
                    self._old[sig] = old
                    signal.signal(sig, self._handler)
        return self

    def __exit__(self, *exc):
        self.finished = True
        if not self.keep_until_exit:
            for sig, old in self._old.items():
                signal.signal(sig, old)
            self._old = {}
        return False

    @property
    def exit_code(self) -> int:
        return 128 + int(self.signum)

    def _handler(self, signum, frame):
        if self.finished:
            return
        self.signum = signum
        now = time.monotonic()
        if self.pending or self.immediate:
            if not self.supervising:
                raise KeyboardInterrupt
            self.deadline = now  # a second signal: stop at once
            return
        self.pending = True
        self.deadline = now + self.GRACE_S
        what = "Interrupt" if signum == signal.SIGINT else "Terminate signal"
        click.echo(f"{what}: stopping (again to stop at once)", err=True)

    @contextlib.contextmanager
    def at_once(self):
        """A pure-Python blocking step (reading stdin): Ctrl-C stops it at once."""
        self.check()
        self.immediate = True
        try:
            yield
        finally:
            self.immediate = False

    def check(self) -> None:
        """Raise KeyboardInterrupt if Ctrl-C was pressed (call only outside numba kernels)."""
        if self.pending:
            raise KeyboardInterrupt

    def supervise(self, fn):
        """``fn()`` in a thread of its own, while this (main) thread obeys the signals
        (:func:`tinbuild.pipeline.run_abandonable`); its result, or what it raised. Outside
        the main thread (no handlers), ``fn()`` here."""
        if not self._old:
            return fn()
        from tinbuild.pipeline import Abandoned, run_abandonable

        self.supervising = True
        try:
            return run_abandonable(fn, lambda: self.deadline is not None
                                   and time.monotonic() >= self.deadline)  # fmt: skip
        except Abandoned as stop:
            if self.keep_until_exit:  # the console command: end the process, the run with it
                _say_stopped(self, stop.written, stop.tiles)
                for stream in (sys.stdout, sys.stderr):
                    with contextlib.suppress(Exception):
                        stream.flush()
                stop.remove_temporaries()
                os._exit(self.exit_code)
            raise
        finally:
            self.supervising = False


def _say_stopped(guard: _InterruptGuard, written: list, tiles: int | None = None,
                 more: str | None = None) -> None:  # fmt: skip
    """The last line of a stopped run: what is on disk (a batch: the tiles whose outputs are
    committed, counted as they commit; ``more``: what else may be)."""
    what = "Interrupted" if guard.signum == signal.SIGINT else "Terminated"
    if tiles is not None:
        done = f"stopped after writing the outputs of {tiles} tile(s)"
        done = (done if tiles else "no tile written") + (f" ({more})" if more else "")
        click.echo(f"{what}: {done}; rerun with --skip-existing to finish the batch.", err=True)
    elif written:
        done = ", ".join(written)
        click.echo(f"{what}: stopped after writing {done}; nothing else written.", err=True)
    else:
        click.echo(f"{what}: nothing written.", err=True)


@click.command(
    name="tinbuild",
    context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100},
)
@click.argument("inputs", nargs=-1, required=True, metavar="INPUT...")
@click.option(
    "-o",
    "--output",
    "outputs",
    multiple=True,
    required=True,
    metavar="OUTPUT",
    help="Output file; its extension picks the format. Repeat for several outputs.",
)
@click.option("--overwrite", is_flag=True, help="Replace existing outputs (and report).")
@click.option(
    "--skip-existing",
    is_flag=True,
    help="When every output already exists, do nothing and exit 0 (a rerun after a crash); "
    "when only some do, it is an error naming them. Tiles: per tile, so a rerun of a killed or "
    "failed batch redoes only the missing tiles.",
)
@click.option(
    "-f",
    "--driver",
    metavar="DRIVER",
    help="Output driver (GPKG, 'ESRI Shapefile', GeoJSON, FlatGeobuf, GTiff, COG, AAIGrid, "
    "LandXML, PLY, OBJ, 2DM, DXF) when the extension does not say it; -f COG writes a "
    "Cloud-Optimized GeoTIFF.",
)
@click.option(
    "--input-format",
    type=click.Choice(opt.INPUT_FORMATS, case_sensitive=False),
    help="Read every input as this format, whatever its extension.",
)
@click.option(
    "--x", "x_col", metavar="COLUMN", help="x column of text input: name or 1-based index."
)
@click.option(
    "--y", "y_col", metavar="COLUMN", help="y column of text input: name or 1-based index."
)
@click.option(
    "--z",
    "z_col",
    metavar="COLUMN",
    help="z column of text input (name or 1-based index), or z field of vector points.",
)
@click.option(
    "--value",
    metavar="NAME",
    help="Build the surface (DEM, contours, triangle attributes) from this value per point "
    "instead of z: a LAS dimension (intensity, gps_time, return_number, classification, extra "
    "bytes), a text column (name or 1-based index) or a vector attribute. The TIN keeps z.",
)
@click.option(
    "--layer",
    metavar="NAME",
    help="The layer of vector inputs with several (a GeoPackage with points and lines).",
)
@click.option(
    "--band",
    type=click.IntRange(min=1),
    metavar="N",
    help="The band of raster inputs (1-based; default 1): every data cell's centre is a point.",
)
@click.option(
    "--classes",
    type=opt.ClassesParam(),
    help="Keep only these LAS classification codes, e.g. 2 (ground) or 2,9; all keeps every point. "
    "Default: every class but noise (7, 18), and no withheld or overlap point.",
)
@click.option(
    "--returns",
    type=click.Choice(["all", "first", "last"], case_sensitive=False),
    default="all",
    show_default=True,
    help="LAS returns to keep (for files without classification: last returns ~ the ground).",
)
@click.option(
    "--skip-bad-rows",
    is_flag=True,
    help="Skip (and count) text rows that do not parse instead of failing.",
)
@click.option(
    "--crs", metavar="CRS", help="CRS of the input (EPSG:xxxx, WKT, PROJ); wins over the file's."
)
@click.option(
    "--to-crs", metavar="CRS", help="Reproject the points to this CRS before triangulating."
)
@click.option(
    "--duplicates",
    type=click.Choice(opt.DUPLICATE_RULES, case_sensitive=False),
    default="first",
    show_default=True,
    help="z of points with the same x, y: keep the first/last, the min/max, the mean, or fail.",
)
@click.option(
    "--tolerance",
    type=click.FloatRange(min=0.0),
    default=0.0,
    show_default=True,
    help="Points closer than this in x, y are merged as duplicates.",
)
@click.option(
    "--max-edge",
    type=opt.MaxEdgeParam(),
    help="Drop every triangle with a 2D edge longer than L (or auto), anywhere: gaps inside the "
    "data (lakes, voids) become holes / nodata, as in PDAL, WhiteboxTools, LAStools -kill, lidR.",
)
@click.option(
    "--concavity",
    type=opt.MaxEdgeParam(),
    help="Peel triangles whose boundary edge is longer than L (or auto) from the outside in "
    "only: no interior holes (LAStools -concavity; what --max-edge did before).",
)
@click.option(
    "--clip",
    type=click.Path(dir_okay=False),
    metavar="AREA",
    help="Keep only the triangles inside the polygons of this vector file.",
)
@click.option(
    "--breaklines",
    "breaklines",
    type=click.Path(dir_okay=False),
    multiple=True,
    metavar="LINES",
    help="Hard breaklines (vector lines, with or without Z): their segments become TIN edges. "
    "Repeatable.",
)
@click.option(
    "--soft-breaklines",
    "soft_breaklines",
    type=click.Path(dir_okay=False),
    multiple=True,
    metavar="LINES",
    help="Soft breaklines: TIN edges as well, marked soft (hard wins where they meet). Repeatable.",
)
@click.option(
    "--breakline-z",
    type=click.Choice(["line", "surface"], case_sensitive=False),
    default="line",
    show_default=True,
    help="z of breakline vertices when the lines have Z: the line's own, or the points' surface "
    "(lines without Z always take the surface).",
)
@click.option(
    "--flatten",
    type=click.Path(dir_okay=False),
    metavar="POLYGONS",
    help="Hydro-flatten the water of these polygons (lakes, reservoirs, double-line rivers; any "
    "vector file GDAL reads): the points inside are dropped, the shoreline is a hard breakline "
    "at the level and the surface inside is flat at it; holes (islands) keep their ground. "
    "The level: the lowest ground along the shoreline, or --flatten-z.",
)
@click.option(
    "--flatten-z",
    metavar="FIELD",
    help="The attribute of the --flatten polygons holding each one's water level (default: "
    "the lowest elevation of the points' TIN along its shoreline).",
)
@click.option(
    "--base",
    type=opt.BaseParam(),
    help="Volumes: cut (the TIN above) and fill (below) of the kept TIN against this level or "
    "raster (each cell's value over its square; warped if in another CRS), exact per "
    "triangle; printed, and in the --report under volume.",
)
@click.option(
    "--volume-areas",
    type=click.Path(dir_okay=False),
    metavar="POLYGONS",
    help="With --base: also the volume inside each of these polygons (a stockpile, a pit), "
    "one row each.",
)
@click.option(
    "--contours",
    type=opt.PositiveFloat(),
    metavar="INTERVAL",
    help="Also trace contour lines on the TIN every INTERVAL of z: a 'contours' layer in a "
    ".gpkg, a NAME_contours file next to a .shp/.geojson/.fgb.",
)
@click.option(
    "--contour-base",
    type=opt.FiniteFloat(),
    metavar="BASE",
    help="The contours are at BASE + k x INTERVAL (default 0).",
)
@click.option(
    "--report",
    "report_path",
    type=click.Path(),
    metavar="FILE.json",
    help="Write counts, trimmed triangles, comparisons, flips and seconds per phase as JSON "
    "('-': to standard output). Tiles: one report of the batch, per tile and in total.",
)
@click.option(
    "--verify", is_flag=True, help="Check the TIN is exactly Delaunay (O(n)); fail if not."
)
@click.option(
    "--z-tolerance",
    type=opt.PositiveFloat(),
    metavar="T",
    help="Simplify: keep few points, so that every input point lies within T (z units) of the "
    "TIN, worst-fitting point first (greedy insertion; breaklines and clip rings kept whole; a "
    "raster in blocks of 64 cells, the same in tiles).",
)
@click.option(
    "--max-points",
    type=click.IntRange(min=3),
    metavar="N",
    help="Simplify: keep the N most important points (the worst-fitting first); with "
    "--z-tolerance, whichever is reached first (one run only: not with tiles).",
)
@click.option(
    "-r",
    "--res",
    type=opt.PositiveFloat(),
    multiple=True,
    callback=opt.check_res,
    help="DEM cell size; give it twice for x then y (-r 2 -r 1). Default: from the point spacing.",
)
@click.option(
    "--bounds",
    nargs=4,
    type=float,
    callback=opt.check_bounds,
    metavar="LEFT BOTTOM RIGHT TOP",
    help="DEM extent: the outer edges of the cells. Default: the data extent.",
)
@click.option(
    "--tap", is_flag=True, help="Snap the DEM bounds to multiples of --res (aligned tiles)."
)
@click.option(
    "--like",
    type=click.Path(exists=True, dir_okay=False),
    metavar="FILE",
    help="Copy the grid (transform, size, CRS) of this raster.",
)
@click.option(
    "-t",
    "--dtype",
    type=click.Choice(["float32", "float64"], case_sensitive=False),
    default="float32",
    show_default=True,
    help="DEM data type.",
)
@click.option(
    "--nodata",
    type=opt.NodataParam(),
    default=-9999.0,
    show_default=True,
    help="DEM value of cells outside the TIN: a number or nan.",
)
@click.option(
    "--co",
    "creation_options",
    type=opt.CreationOptionParam(),
    multiple=True,
    callback=opt.check_creation_options,
    help="GDAL creation option for the DEM, repeatable (--co COMPRESS=LZW --co BLOCKXSIZE=512).",
)
@click.option(
    "--max-grid-cells",
    type=click.IntRange(min=1),
    default=2**32,
    show_default=True,
    metavar="N",
    help="Refuse a DEM grid of more cells than this before any work (a typo in --res, or the "
    "default cell size of a near-degenerate extent).",
)
@click.option(
    "--overviews",
    is_flag=True,
    help="Add overviews (reduced-resolution copies) to the DEM. Alone this is not a COG (the "
    "layout differs): write one with -f COG, which always has overviews.",
)
@click.option(
    "--preview",
    type=click.Path(),
    metavar="FILE.png",
    help="Also write a hillshaded, coloured quick-look PNG of the DEM (needs matplotlib).",
)
@click.option(
    "--also",
    type=opt.AlsoParam(),
    help="Also write these rasters of the TIN's facets next to the DEM, on its grid: "
    "dem_slope.tif, dem_aspect.tif, dem_hillshade.tif (any of slope,aspect,hillshade), and "
    "dem_dz.tif: the DEM minus the --base (dz).",
)
@click.option(
    "--z-factor",
    type=opt.PositiveFloat(),
    help="Vertical exaggeration for --also slope and hillshade, as gdaldem -z (default 1; "
    "about 1/111120 for a DEM in degrees with elevations in metres).",
)
@click.option(
    "--azimuth",
    type=opt.FiniteFloat(),
    help="Hillshade: direction of the light, degrees clockwise from north (default 315).",
)
@click.option(
    "--altitude",
    type=click.FloatRange(0.0, 90.0),
    help="Hillshade: height of the light above the horizon, degrees (default 45).",
)
@click.option(
    "--slope-percent", is_flag=True, help="--also slope in percent, not degrees (gdaldem -p)."
)
@click.option(
    "--zero-for-flat",
    is_flag=True,
    help="--also aspect: 0 on flat triangles instead of nodata (gdaldem -zero_for_flat).",
)
@click.option(
    "--qgis-style",
    is_flag=True,
    help="Also write QGIS styles: a .qml (an elevation colour ramp) next to each output; "
    "in a .gpkg, one default style per layer inside the file (table layer_styles).",
)
@click.option(
    "--progress",
    is_flag=True,
    help="Print GDAL's 0...10...20...100 - done. progress per output on standard error, also when "
    "it is not a terminal (logs, batch scripts).",
)
@click.option(
    "--tile-size",
    type=opt.PositiveFloat(),
    metavar="S",
    help="Tiles: cut the inputs' extent into S x S tiles aligned at multiples of S, one run "
    "each; every -o is a pattern with {tile} ({x}_{y}, the core's lower-left corner), {x}, "
    "{y}, {col}, {row}.",
)
@click.option(
    "--each",
    is_flag=True,
    help="Tiles: one tile per input file, its core the file's extent (patterns also take "
    "{stem}, the file name without extension).",
)
@click.option(
    "--buffer",
    type=opt.BufferParam(),
    help="Tiles: read this far around each core (map units), once; or auto (the default): "
    "then also what the batch's index names, until the tile provably equals one run over all "
    "inputs.",
)
@click.option(
    "-j",
    "--jobs",
    type=click.IntRange(min=1),
    metavar="N",
    help="Tiles: run N tiles at a time, in N worker processes (default 1).",
)
@click.option(
    "--scheduler",
    metavar="ADDRESS",
    help="Tiles: run them on a running dask.distributed scheduler (tcp://host:8786) instead "
    "of here; needs pip install 'tinbuild[dask]'; not with -j > 1.",
)
@click.option(
    "--mosaic",
    metavar="PATH",
    help="Tiles: after them, write the tile DEMs (the first DEM -o) as one PATH.vrt (a GDAL VRT, "
    "relative paths) or PATH.tif (a Cloud-Optimized GeoTIFF); only if no tile failed.",
)
@click.option("-q", "--quiet", is_flag=True, help="No warnings, no progress: errors only.")
@click.option("-v", "--verbose", count=True, help="Say what happens (-vv: debug details).")
@click.version_option(
    __version__, "--version", prog_name="tinbuild", message="%(prog)s %(version)s"
)
@click.pass_context
def cli(ctx, quiet, verbose, progress, **kwargs):
    """Build an exact Delaunay TIN from elevation points; write it as a TIN or a DEM.

    \b
      tinbuild INPUT... -o OUTPUT [options]

    INPUT is delimited text (.csv .txt .xyz .pts, or - for standard input), vector points (.shp
    .gpkg .geojson .fgb), lidar (.las .laz) or a raster (.tif .tiff .asc .vrt .img .hgt .dem .bil
    .flt, or any GDAL raster with --input-format raster: every data cell's centre is a point, of
    --band N); the format comes from the extension (--input-format to override). Several inputs
    are merged into one TIN. Text columns are found from the header
    (x/y/z, easting/northing/elevation, lon/lat/alt, E/N/H in any case) or named with --x --y --z.

    The output format comes from the extension of -o (-f to override): .shp .gpkg .geojson .fgb
    write the TIN, one 3D triangle per feature with the attributes id, z_min, z_max, z_mean,
    area_2d, area_3d, slope_deg, slope_pct, aspect (-1 where flat), max_edge, nbr1 nbr2 nbr3 (a
    .gpkg also gets the layers nodes, edges and hull); .tif .tiff .asc write a DEM; .xml .landxml a
    LandXML 1.2 surface; .ply .obj .2dm a mesh; .dxf a CAD drawing (a 3DFACE per triangle on
    layer TIN, contours as 3D polylines on layer CONTOURS). -o may be repeated: all outputs come
    from the same (trimmed) TIN. --contours INTERVAL also traces contour lines on the TIN's
    triangles: a layer 'contours' in a .gpkg, a file NAME_contours.EXT next to a .shp .geojson
    .fgb, the layer CONTOURS of a .dxf.

    --flatten WATER.gpkg hydro-flattens lakes, reservoirs and double-line rivers: each polygon
    (cut to the points' hull; polygons that touch are one water body) loses the points inside,
    its shoreline becomes a hard breakline at its level and every triangle inside is flat at
    it; islands (holes) keep their ground. The level is the lowest elevation of the TIN of the
    points outside the water along the polygon's rings (at their vertices and where they cross
    the TIN's edges), so the water is at or below the ground around it; --flatten-z FIELD takes
    it from an attribute. --max-edge and --concavity leave the water's triangles.

    --base LEVEL|RASTER computes the cut (TIN above the base) and fill (below) volumes of the
    kept TIN, exactly per triangle (split along the zero line); a raster base is its cells
    (each cell's value over its square, nodata and outside: no base). One line says them, the
    --report has them under volume; --volume-areas POLYGONS adds one row per polygon, --also dz
    writes DEM_dz.tif (the DEM minus the base).

    DEMs are pixel-is-area: a cell is a rectangle of --res, --bounds are the outer edges of the
    cells (as in gdal_translate and rio), and each cell holds the TIN's plane at the cell CENTRE
    (linear interpolation in the triangle that contains the centre). A cell whose centre lies
    outside the TIN, or in triangles removed by --max-edge, --concavity or --clip, gets --nodata.
    Without --res (or --like) the cell size is sqrt(hull area / number of points), about one
    point per cell, rounded down to 1, 2 or 5 x 10^k.

    --also slope,aspect,hillshade writes DEM_slope.tif, DEM_aspect.tif, DEM_hillshade.tif next to
    the DEM, on its grid, as gdaldem defines them (degrees, aspect clockwise from north and nodata
    where flat, hillshade 1..255 Byte), each cell from the plane of the triangle that gives the DEM
    cell its value: the same data cells as the DEM, no lost edge pixel. --qgis-style writes a QGIS
    style (same name, .qml: an elevation ramp) next to each output; a .gpkg holds its layers'
    styles inside (table layer_styles), with no .qml.

    --max-edge L drops every triangle with a 2D edge longer than L, wherever it is: besides the
    hull's slivers, lakes without returns and other voids inside the data become holes in the TIN
    and nodata in a DEM (the meaning of PDAL, WhiteboxTools, LAStools -kill and lidR; before,
    --max-edge meant the peel that is now --concavity). --concavity L peels triangles from the
    outside inwards while their side on the boundary is longer than L: the outline follows the
    data, and interior triangles stay, however long their edges. auto, for either, is L = 5 x the
    median 2D length of the TIN's triangle sides (the typical point spacing). Both may be given
    (the peel first, then --max-edge); they trim every output alike.

    The CRS comes from the input (.prj sidecar, LAS header, GeoPackage) or --crs, which wins (with a
    warning when the file disagrees). Warnings and progress go to standard error; standard output
    stays empty (unless --report -). An existing output is never replaced without --overwrite;
    outputs are written to temporary files and renamed into place together at the end, so a failed
    or interrupted run leaves nothing behind.

    --z-tolerance T keeps only the points a TIN needs to stay within T of every input point
    (greedy insertion, the worst-fitting point first; checked against every point); --max-points
    N keeps the N most important. The report gives the points kept and the max and RMS error.

    Exit status: 0 success; 1 data or runtime error (one line "Error: ..."); 2 usage error (unknown
    option, bad option value); 130 interrupted (Ctrl-C), 143 terminated (SIGTERM).

    Tiles: --tile-size S or --each run one job per tile and write, per tile, only its core (DEM
    cells whose centres lie in it, triangles whose centroid does) from the points of the core and
    a --buffer around it; with --buffer auto each tile is certified (by the empty-circle property,
    from an index of the whole collection made as its inputs are read once) to equal one run over
    all the inputs, borders included; a tile that is not is a warning. -j N runs N
    tiles at a time, --scheduler ADDRESS runs them on a Dask cluster. --skip-existing resumes a
    batch (tiles whose outputs exist are not redone), --mosaic dem.vrt|dem.tif puts the tile DEMs
    together, --report writes one JSON report of the batch. Tiled DEMs need --res (or --like);
    breaklines and --clip tile exactly (lines inside the points' hull), so does --flatten, with
    them too; --z-tolerance tiles rasters exactly (each tile simplifies the blocks of 64 cells
    meeting its core; not yet with lines, water, --concavity, --to-crs or --tolerance, nor on
    scattered points), --max-points is not taken in tiles; volumes (--base) add up over the
    tiles exactly.

    \b
    Examples:
      tinbuild sample_data/meuse.csv -o meuse.gpkg
      tinbuild sample_data/MASS_topo.csv --x x --y y --z z -o topo.shp
      tinbuild survey.csv -o tin.shp --concavity auto --report run.json
      tinbuild a.laz b.laz --classes 2 -o tin.gpkg -o dem.tif --res 1 --tap
      tinbuild points.xyz -o dem.tif --res 0.5 --bounds 0 0 100 100 --nodata nan
      tinbuild points.xyz -o dem.tif --res 1 --also slope,hillshade --qgis-style
      tinbuild survey.csv -o tin.gpkg --concavity auto --contours 0.5
      tinbuild ground.laz --classes 2 -o dem.tif --res 1 --flatten lakes.gpkg
      tinbuild survey.csv -o tin.dxf --contours 1 --base 100 --volume-areas piles.gpkg
      tinbuild ground.laz --classes 2 -o dem.tif --res 1 --max-edge 5 --concavity auto
      cat points.xyz | tinbuild - --crs EPSG:25832 -o tin.fgb
      tinbuild tiles/*.laz --each -o dem/{stem}.tif --res 1 --tap -j 2 --mosaic dem.vrt

    """
    handler, old_logging = _setup_logging(quiet, verbose)
    kwargs_progress = progress and not quiet
    guard = _InterruptGuard()
    result = None
    try:
        with guard, warnings.catch_warnings():
            warnings.showwarning = _show_warning
            tiling = {k: kwargs.pop(k) for k in _TILING}
            job = _job(kwargs, guard)
            show = (not quiet) and sys.stderr is not None and sys.stderr.isatty()
            display = _progress_display(show, gdal_style=kwargs_progress)
            handler.break_line = display.break_line
            if tiling["tile_size"] is not None or tiling["each"]:
                return guard.supervise(lambda: _run_tiled(
                    job, tiling, guard, handler.display_level, quiet,
                    kwargs_progress and display))  # fmt: skip
            _untiled(tiling)
            result = guard.supervise(
                lambda: _run(job, progress=display, cancel=lambda: guard.pending)
            )
            if job.report == "-" and not result.skipped:
                from tinbuild.report import report_text

                click.echo(report_text(result.report), nl=False)  # the only thing on stdout
            guard.check()
    except (KeyboardInterrupt, Cancelled, _KernelInterrupted) as exc:
        _say_stopped(guard, _written(exc, result), getattr(exc, "tiles", None),
                     getattr(exc, "tiles_more", None))  # fmt: skip
        ctx.exit(guard.exit_code)
    except ParameterError as exc:
        raise click.BadParameter(exc.render(flag), param_hint=_hint(exc.param)) from None
    except (TinbuildError, OSError) as exc:
        raise click.ClickException(_one_line(exc) + _already(_written(exc, result))) from None
    except MemoryError as exc:
        msg = "out of memory; split the input into tiles (or use a coarser --res for a DEM)"
        raise click.ClickException(msg + _already(_written(exc, result))) from None
    except Exception as exc:
        if _is_library_error(exc):
            msg = f"{type(exc).__name__}: {_one_line(exc)}"
            raise click.ClickException(msg + _already(_written(exc, result))) from None
        raise
    finally:
        log.removeHandler(handler)
        log.setLevel(old_logging[0])
        log.propagate = old_logging[1]


#: The options of the tiled modes (not Job fields).
_TILING = ("tile_size", "each", "buffer", "jobs", "scheduler", "mosaic")


def _untiled(tiling: dict) -> None:
    """--buffer, -j, --scheduler and --mosaic belong to the tiled modes."""
    for name in _TILING[2:]:
        if tiling[name] is not None:
            raise ParameterError(
                name, f"{flag(name)} applies to tiles: give --tile-size S or --each"
            )


def _run_tiled(job, tiling: dict, guard: _InterruptGuard, level: int, quiet: bool,
               progress=None) -> None:  # fmt: skip
    """The batch: plan every tile (all checked before any work), run them, sum up; a failed
    tile is an error (exit 1) once the others are done. ``progress`` (--progress): the tiles
    done, GDAL-style."""
    from tinbuild.collection import plan_tiles, run_tiles

    plan = plan_tiles(job, tile_size=tiling["tile_size"], each=tiling["each"],
                      buffer="auto" if tiling["buffer"] is None else tiling["buffer"],
                      log_level=level)  # fmt: skip
    try:
        batch = run_tiles(plan, jobs=tiling["jobs"] or 1, cancel=lambda: guard.pending,
                          names=flag, scheduler=tiling["scheduler"],
                          mosaic=tiling["mosaic"], progress=progress or None)  # fmt: skip
    except (Cancelled, TinbuildError, OSError) as exc:
        done = getattr(exc, "batch", None)
        if done is not None:
            if isinstance(exc, Cancelled):
                exc.tiles = len(done.named("done")) if done.committed is None else done.committed
                if done.settings.get("scheduler") is not None:  # (the tasks that were running)
                    exc.tiles_more = "tiles that were running on the cluster may be written too"
            if not quiet:
                click.echo(done.line(), err=True)
        raise
    if not quiet:
        click.echo(batch.line(), err=True)
        if batch.volume_line() is not None:
            click.echo(batch.volume_line(), err=True)
    failed = batch.named("failed")
    if failed:
        raise click.ClickException(
            f"{len(failed)} of {plan.total} tile(s) failed ({', '.join(failed)}); the other "
            "tiles are written"
            + (f"; {batch.mosaic_error}" if batch.mosaic_error else "")
            + (f"; {batch.preview_error}" if batch.preview_error else "")
            + "; rerun with --skip-existing to redo only the failed ones"
        )


class _KernelInterrupted(Exception):
    """A signal raised inside a numba kernel: numba hands it back as a SystemError."""


def _run(job, **kw):
    from tinbuild.pipeline import run

    try:
        return run(job, names=flag, **kw)
    except SystemError as exc:
        cause = exc.__cause__ or exc.__context__
        if isinstance(cause, KeyboardInterrupt):
            stop = _KernelInterrupted(*exc.args)
            stop.written = getattr(exc, "written", [])
            raise stop from cause
        raise


def _written(exc: BaseException, result) -> list[str]:
    """The files complete when ``exc`` stopped the run."""
    if result is not None:
        return list(result.written)
    return list(getattr(exc, "written", None) or [])


#: Job fields whose command option is not ``--`` + the field name with ``-`` for ``_``.
_FLAGS = {"driver": "-f", "outputs": "-o", "inputs": "INPUT", "report": "--report"}
_HINTS = {"driver": "'-f' / '--driver'", "outputs": "'-o' / '--output'", "res": "'-r' / '--res'",
          "inputs": "INPUT", "jobs": "'-j' / '--jobs'"}  # fmt: skip
#: Parsed option names that differ from the Job's fields.
_FIELDS = {"x_col": "x", "y_col": "y", "z_col": "z", "report_path": "report",
           "creation_options": "co"}  # fmt: skip


def flag(name: str) -> str:
    """How messages name a Job parameter on the command line: ``max_edge`` -> ``--max-edge``."""
    return _FLAGS.get(name) or "--" + name.replace("_", "-")


def _hint(name: str | None) -> str | None:
    if name is None:
        return None
    return _HINTS.get(name) or f"'{flag(name)}'"


def _job(kwargs: dict, guard: _InterruptGuard):
    """The :class:`tinbuild.Job` of the parsed options; ``-`` reads standard input here."""

    def read_stdin() -> bytes:
        stdin = sys.stdin
        if stdin is None:
            raise InputError("standard input is closed: nothing to read for input -")
        raw = getattr(stdin, "buffer", stdin)  # bytes: the readers detect encodings
        if raw.isatty():
            log.warning("reading points typed on the terminal (INPUT -); end them with Ctrl-D")
        with guard.at_once():
            return raw.read()

    from tinbuild.job import Job

    values = {_FIELDS.get(k, k): v for k, v in kwargs.items()}
    if values["report"] == "-" and (sys.stdout is None or sys.stdout.closed):
        raise OutputError("standard output is closed: the report (--report -) cannot be written")
    # keep_data=False: the command needs no Result data after the run, so the run frees them
    return Job(**values, stdin=read_stdin if "-" in values["inputs"] else None, keep_data=False)


def _progress_display(enabled: bool, gdal_style: bool = False):
    """``progress(label, done, total)``: a bar on stderr per label when ``enabled`` (a terminal),
    or with ``gdal_style`` GDAL's ``0...10...20...30...40...50...60...70...80...90...100 - done.``
    per label, which logs and scripts can read. ``progress.break_line()`` ends a dots line that
    is still open before a message is printed; the next call prints the label and the dots so
    far again (``writing 240 tiles: 0...10...20``), so every line stays a readable progress line."""
    bars: dict[str, list] = {}

    def bar(label: str, done: int, total: int) -> None:
        if label not in bars:
            b = click.progressbar(length=max(int(total), 1), label=label, file=sys.stderr)
            b.__enter__()
            bars[label] = [b, 0]
        state = bars[label]
        state[0].update(int(done) - state[1])
        state[1] = int(done)
        if done >= total:
            state[0].__exit__(None, None, None)

    def marks(first: int, last: int) -> str:
        return "".join(str(k // 4 * 10) if k % 4 == 0 else "." for k in range(first, last + 1))

    def dots(label: str, done: int, total: int) -> None:
        if label not in bars:
            bars[label] = [0, True]
            click.echo(f"{label}: 0", err=True, nl=False)
        elif not bars[label][1]:  # reopened after a message: the label and the dots so far
            click.echo(f"{label}: {marks(0, bars[label][0])}", err=True, nl=False)
            bars[label][1] = True
        shown = bars[label][0]
        ticks = 40 if done >= total else int(40 * done / max(int(total), 1))
        text = marks(shown + 1, ticks)
        bars[label][0] = max(ticks, shown)
        if ticks == 40:
            text += " - done.\n"
            bars[label][0] = 41
        click.echo(text, err=True, nl=False)

    def progress(label: str, done: int, total: int) -> None:
        if gdal_style:
            if bars.get(label, [0])[0] <= 40:
                dots(label, done, total)
        elif enabled:
            bar(label, done, total)

    def break_line() -> None:
        for state in bars.values():
            if gdal_style and state[0] <= 40 and state[1]:
                click.echo("", err=True)
                state[1] = False

    progress.break_line = break_line
    return progress


def main(argv=None):
    """Console entry point (``tinbuild = tinbuild.cli.main:main``). Once the command is done
    (its outputs committed, or its error said) the process exits with the command's status,
    whatever signal comes during the interpreter's exit (:func:`_exiting`)."""
    _InterruptGuard.keep_until_exit = True
    try:
        return cli.main(args=argv, prog_name="tinbuild")
    except SystemExit as exc:
        code = exc.code
        _exiting(code if isinstance(code, int) else (0 if code is None else 1))
        raise


#: The exit status once the command is done (:func:`_exiting`), else None.
_EXIT_STATUS: list = [None]


def _exiting(status: int) -> None:
    """The command is done and the process exits with ``status``: SIGINT / SIGTERM from now on
    end it at once with that status (an exit that hangs is still stopped; the outputs are
    committed), and are ignored in the interpreter's last moments (:func:`_ignore_signals`:
    Python restores the default handlers there, and the process would die by the signal)."""
    _EXIT_STATUS[0] = status
    for sig in _InterruptGuard.SIGNALS:
        if signal.getsignal(sig) is not signal.SIG_IGN:
            signal.signal(sig, _exit_now)


def _exit_now(signum, frame) -> None:
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(_EXIT_STATUS[0])


@atexit.register  # (registered before the libraries' own: it runs after them)
def _ignore_signals() -> None:
    if _EXIT_STATUS[0] is not None:
        for sig in _InterruptGuard.SIGNALS:
            signal.signal(sig, signal.SIG_IGN)


if __name__ == "__main__":  # pragma: no cover
    main()
