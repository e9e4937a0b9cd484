"""The ``tinbuild`` command: points in, TIN (shapefile, GeoPackage, ...) or DEM (GeoTIFF) out.

A thin layer over the library: it parses options, checks what can be checked before any work
(outputs that exist, folders that cannot be written), calls the readers, ``triangulate``, the
trimming masks and the writers, and turns their typed errors into one-line messages.

Nothing heavy is imported at module level: ``tinbuild --help`` must not load numba, numpy's
friends or the GDAL bindings (fiona, rasterio, pyogrio, laspy, pyproj, shapely).
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import signal
import sys
import tempfile
import threading
import time
import warnings

import click

from tinbuild import __version__
from tinbuild.cli import options as opt
from tinbuild.errors import InputError, OutputError, TinbuildError

log = logging.getLogger("tinbuild")

#: Library modules whose own exception classes are turned into one-line errors too, as a safety
#: net under the typed errors that tinbuild's readers and writers raise.
_LIBRARY_ERROR_MODULES = {"fiona", "rasterio", "pyogrio", "laspy", "pyproj", "shapely"}


class _ClickEchoHandler(logging.Handler):
    """Log records to standard error through click (so CliRunner captures them too).

    Warnings are also collected for the ``--report``, even when ``-q`` hides them.
    """

    def __init__(self, display_level: int):
        super().__init__(logging.NOTSET)
        self.display_level = display_level
        self.warnings: list[str] = []

    def emit(self, record):
        try:
            msg = record.getMessage()
            if record.levelno == logging.WARNING:
                self.warnings.append(msg)
            if record.levelno < self.display_level:
                return
            if record.levelno >= logging.WARNING:
                prefix = "Warning: " if record.levelno < logging.ERROR else "Error: "
                msg = prefix + msg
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
    log.setLevel(min(level, logging.WARNING))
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
    else:
        msg = str(exc) or type(exc).__name__
    return " ".join(msg.split())


def _already(written: list[str]) -> str:
    """Tail of an error message when earlier outputs of the run are already complete."""
    return f" (already written, complete: {', '.join(written)})" if written else ""


def _is_library_error(exc: BaseException) -> bool:
    return type(exc).__module__.split(".")[0] in _LIBRARY_ERROR_MODULES


def _check_folder(path: str) -> None:
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise OutputError(f"cannot write {path}: the folder {folder} does not exist")
    # os.access() says yes to root even on read-only file systems: try a real file instead.
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".tinbuild-probe-")
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise OutputError(f"cannot write {path}: {reason.lower()} in {folder}") from None
    os.close(fd)
    os.unlink(probe)


def _targets(path: str, kind: str, driver: str) -> list[str]:
    """The files an output may create (the writers refuse to clobber any of them)."""
    stem = os.path.splitext(path)[0]
    if driver == "ESRI Shapefile":
        return [path, *(stem + ext for ext in opt.SHAPEFILE_SIDECARS)]
    if driver == "AAIGrid":
        return [path, stem + ".prj", path + ".aux.xml"]
    if driver == "2DM":
        return [path, stem + ".prj"]  # the CRS of a 2DM mesh goes to a .prj sidecar
    if kind == "raster":
        return [path, path + ".aux.xml"]
    return [path]


def _derived_targets(path: str, driver: str, also, qgis_style: bool) -> list[str]:
    """Files a DEM's ``--also`` siblings (and their styles) may create."""
    stem, ext = os.path.splitext(path)
    out = []
    for name in also or ():
        sib = f"{stem}_{name}{ext}"
        out += _targets(sib, "raster", driver)
        if qgis_style:
            out.append(f"{stem}_{name}.qml")
    return out


def _check_not_existing(paths: list[str], overwrite: bool) -> None:
    if overwrite:
        return
    for target in paths:
        if os.path.lexists(target):
            raise OutputError(f"{target} already exists; use --overwrite to replace it")


def _validate_crs(value: str | None, hint: str):
    if value is None:
        return None
    import pyproj

    try:
        return pyproj.CRS.from_user_input(value)
    except pyproj.exceptions.CRSError as exc:
        raise click.BadParameter(
            f"{value!r} is not a CRS that pyproj understands ({_one_line(exc)})", param_hint=hint
        ) from None


class _InterruptGuard:
    """Ctrl-C (SIGINT) and SIGTERM handling that cannot crash the interpreter.

    A KeyboardInterrupt raised while a numba kernel hands its arrays back to Python can crash
    the interpreter with a segmentation fault (numba issue #2324; seen here in the sweep), which
    would leave temporary files behind. So the first signal only records the request; the
    command stops at the next check point (between phases, and between the chunks a writer
    reports through its progress callback), where a plain KeyboardInterrupt unwinds the atomic
    writers cleanly. A second signal stops at once. SIGTERM (batch schedulers, ``timeout``) is
    treated like Ctrl-C, so a killed batch job leaves no temporary files either; the exit status
    is 128 + the signal number (130, 143). A signal that was ignored when we started (SIGINT of a
    background job) stays ignored.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.pending = False
        self.immediate = False
        self.signum = signal.SIGINT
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
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old = {}
        return False

    @property
    def exit_code(self) -> int:
        return 128 + int(self.signum)

    def _handler(self, signum, frame):
        self.signum = signum
        if self.pending or self.immediate:
            raise KeyboardInterrupt
        self.pending = True
        what = "Interrupt" if signum == signal.SIGINT else "Terminate signal"
        click.echo(f"{what}: stopping at the end of this step (again to stop now)", err=True)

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


def _progress_factory(enabled: bool, guard: _InterruptGuard):
    """``make(label)`` -> a ``progress(done, total)`` callback for the writers.

    It always checks for a pending Ctrl-C; it draws a bar on stderr only when ``enabled``.
    """

    def make(label: str):
        state = {"bar": None, "done": 0}

        def progress(done: int, total: int) -> None:
            guard.check()
            if not enabled:
                return
            if state["bar"] is None:
                state["bar"] = click.progressbar(
                    length=max(int(total), 1), label=label, file=sys.stderr
                )
                state["bar"].__enter__()
            bar = state["bar"]
            bar.update(int(done) - state["done"])
            state["done"] = int(done)
            if done >= total:
                bar.__exit__(None, None, None)

        return progress

    return make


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
    "-f",
    "--driver",
    metavar="DRIVER",
    help="Output driver (GPKG, 'ESRI Shapefile', GeoJSON, FlatGeobuf, GTiff, AAIGrid, LandXML, "
    "PLY, OBJ, 2DM) when the extension does not say it.",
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
    "--classes",
    type=opt.ClassesParam(),
    help="Keep only these LAS classification codes, e.g. 2 (ground) or 2,9.",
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
    help="Peel boundary triangles with an edge longer than L (or auto) from the outside in.",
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
    type=click.Path(dir_okay=False),
    metavar="FILE.json",
    help="Write counts, trimmed triangles, comparisons, flips and seconds per phase as JSON "
    "('-': to standard output).",
)
@click.option(
    "--verify", is_flag=True, help="Check the TIN is exactly Delaunay (O(n)); fail if not."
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
    "--overviews", is_flag=True, help="Add overviews (reduced-resolution copies) to the DEM."
)
@click.option(
    "--preview",
    type=click.Path(dir_okay=False),
    metavar="FILE.png",
    help="Also write a hillshaded, coloured quick-look PNG of the DEM (needs matplotlib).",
)
@click.option(
    "--also",
    type=opt.AlsoParam(),
    help="Also write these rasters of the TIN's facets next to the DEM, on its grid: "
    "dem_slope.tif, dem_aspect.tif, dem_hillshade.tif (any of slope,aspect,hillshade).",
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
    help="Also write a QGIS style (.qml, an elevation colour ramp) next to each output.",
)
@click.option("-q", "--quiet", is_flag=True, help="No warnings, no progress: errors only.")
@click.option("-v", "--verbose", count=True, help="Say what happens (-vv: debug details).")
@click.version_option(
    __version__, "--version", prog_name="tinbuild", message="%(prog)s %(version)s"
)
@click.pass_context
def cli(ctx, quiet, verbose, **kwargs):
    """Build an exact Delaunay TIN from elevation points; write it as a TIN or a DEM.

    \b
      tinbuild INPUT... -o OUTPUT [options]

    INPUT is delimited text (.csv .txt .xyz .pts, or - for standard input), vector points (.shp
    .gpkg .geojson .fgb) or lidar (.las .laz); the format comes from the extension (--input-format
    to override). Several inputs are merged into one TIN. Text columns are found from the header
    (x/y/z, easting/northing/elevation, lon/lat/alt, E/N/H in any case) or named with --x --y --z.

    The output format comes from the extension of -o (-f to override): .shp .gpkg .geojson .fgb
    write the TIN, one 3D triangle per feature with the attributes id, z_min, z_max, z_mean,
    area_2d, area_3d, slope_deg, slope_pct, aspect (-1 where flat), max_edge, nbr1 nbr2 nbr3 (a
    .gpkg also gets the layers nodes, edges and hull); .tif .tiff .asc write a DEM; .xml .landxml a
    LandXML 1.2 surface; .ply .obj .2dm a mesh. -o may be repeated: all outputs come from the
    same (trimmed) TIN. --contours INTERVAL also traces contour lines on the TIN's triangles: a
    layer 'contours' in a .gpkg, a file NAME_contours.EXT next to a .shp .geojson .fgb.

    DEMs are pixel-is-area: a cell is a rectangle of --res, --bounds are the outer edges of the
    cells (as in gdal_translate and rio), and each cell holds the TIN's plane at the cell CENTRE
    (linear interpolation in the triangle that contains the centre). A cell whose centre lies
    outside the TIN, or in triangles removed by --max-edge or --clip, gets --nodata. Without --res
    (or --like) the cell size is sqrt(hull area / number of points), about one point per cell,
    rounded down to 1, 2 or 5 x 10^k.

    --also slope,aspect,hillshade writes DEM_slope.tif, DEM_aspect.tif, DEM_hillshade.tif next to
    the DEM, on its grid, as gdaldem defines them (degrees, aspect clockwise from north and nodata
    where flat, hillshade 1..255 Byte), each cell from the plane of the triangle that gives the DEM
    cell its value: the same data cells as the DEM, no lost edge pixel. --qgis-style writes a QGIS
    style (same name, .qml: an elevation ramp) next to each output.

    --max-edge L peels triangles from the outside inwards while their side on the boundary is longer
    than L: the outline follows the data, and interior triangles stay, however long their edges.
    --max-edge auto uses L = 5 x the median 2D length of the TIN's triangle sides (the typical point
    spacing): it removes the long slivers across concave bays and towards outliers, never the
    interior.

    The CRS comes from the input (.prj sidecar, LAS header, GeoPackage) or --crs, which wins (with a
    warning when the file disagrees). Warnings and progress go to standard error; standard output
    stays empty (unless --report -). An existing output is never replaced without --overwrite;
    outputs are written to a temporary file and renamed at the end, so a failed or interrupted run
    leaves nothing behind.

    Exit status: 0 success; 1 data or runtime error (one line "Error: ..."); 2 usage error (unknown
    option, bad option value); 130 interrupted (Ctrl-C), 143 terminated (SIGTERM).

    \b
    Examples:
      tinbuild sample_data/meuse.csv -o meuse.gpkg
      tinbuild sample_data/MASS_topo.csv --x x --y y --z z -o topo.shp
      tinbuild survey.csv -o tin.shp --max-edge auto --report run.json
      tinbuild a.laz b.laz --classes 2 -o tin.gpkg -o dem.tif --res 1 --tap
      tinbuild points.xyz -o dem.tif --res 0.5 --bounds 0 0 100 100 --nodata nan
      tinbuild points.xyz -o dem.tif --res 1 --also slope,hillshade --qgis-style
      tinbuild survey.csv -o tin.gpkg --max-edge auto --contours 0.5
      cat points.xyz | tinbuild - --crs EPSG:25832 -o tin.fgb

    """
    t_start = time.perf_counter()
    handler, old_logging = _setup_logging(quiet, verbose)
    written: list[str] = []
    guard = _InterruptGuard()
    try:
        with guard, warnings.catch_warnings():
            warnings.showwarning = _show_warning
            plan = _plan(kwargs, quiet)
            plan["t_start"] = t_start
            plan["warnings"] = handler.warnings
            plan["guard"] = guard
            plan["progress"] = _progress_factory(plan["show_progress"], guard)
            _run(plan, written)
            guard.check()
    except KeyboardInterrupt:
        what = "Interrupted" if guard.signum == signal.SIGINT else "Terminated"
        if written:
            done = ", ".join(written)
            click.echo(f"{what}: stopped after writing {done}; nothing else written.", err=True)
        else:
            click.echo(f"{what}: nothing written.", err=True)
        ctx.exit(guard.exit_code)
    except (TinbuildError, OSError) as exc:
        raise click.ClickException(_one_line(exc) + _already(written)) from None
    except MemoryError:
        msg = "out of memory; split the input into tiles (or use a coarser --res for a DEM)"
        raise click.ClickException(msg + _already(written)) from None
    except Exception as exc:
        if _is_library_error(exc):
            msg = f"{type(exc).__name__}: {_one_line(exc)}"
            raise click.ClickException(msg + _already(written)) from None
        raise
    finally:
        log.removeHandler(handler)
        log.setLevel(old_logging[0])
        log.propagate = old_logging[1]


def _plan(kw: dict, quiet: bool) -> dict:
    """Usage checks and every check that needs no data: done before any reading."""
    inputs = list(kw["inputs"])
    outputs = list(kw["outputs"])
    driver = kw["driver"]

    if driver is not None and len(outputs) > 1:
        raise click.BadParameter("-f applies to a single output", param_hint="'-f' / '--driver'")
    resolved = [os.path.realpath(p) for p in outputs]
    if len(set(resolved)) != len(resolved):
        raise click.BadParameter("the same output is given twice", param_hint="'-o' / '--output'")
    out = []
    for path in outputs:
        kind, drv = opt.output_kind(path, driver)
        targets = _targets(path, kind, drv)
        if kw["qgis_style"] and kind in ("vector", "raster"):  # TIN triangles and DEMs
            targets.append(os.path.splitext(path)[0] + ".qml")
        if kind == "raster":
            targets += _derived_targets(path, drv, kw["also"], kw["qgis_style"])
        out.append({"path": path, "kind": kind, "driver": drv, "targets": targets})
    owner_of: dict[str, str] = {}
    for o in out:
        for target in o["targets"]:
            real = os.path.realpath(target)
            if real in owner_of and owner_of[real] != o["path"]:
                raise click.BadParameter(
                    f"{target} would be written for both {owner_of[real]} and {o['path']}; "
                    "rename one output",
                    param_hint="'-o' / '--output'",
                )
            owner_of[real] = o["path"]

    if kw["like"] is not None:
        clash = [
            name
            for name, given in (
                ("--res", kw["res"] is not None),
                ("--bounds", kw["bounds"] is not None),
                ("--tap", kw["tap"]),
            )
            if given
        ]
        if clash:
            raise click.BadParameter(
                f"--like copies the whole grid; it cannot be combined with {', '.join(clash)}",
                param_hint="'--like'",
            )
    raster = any(o["kind"] == "raster" for o in out)
    for o in out:
        if o["driver"] != "AAIGrid":
            continue
        # What an ESRI ASCII grid cannot hold is a usage error, found before any work.
        if kw["nodata"] != kw["nodata"]:  # NaN
            raise click.BadParameter(
                f"an ESRI ASCII grid ({o['path']}) cannot use nodata nan; give a number",
                param_hint="'--nodata'",
            )
        if kw["res"] is not None and kw["res"][0] != kw["res"][1]:
            raise click.BadParameter(
                f"an ESRI ASCII grid ({o['path']}) needs square cells; give one --res value",
                param_hint="'-r' / '--res'",
            )
        if kw["overviews"]:
            raise click.BadParameter(
                f"an ESRI ASCII grid ({o['path']}) cannot hold overviews; write a GeoTIFF",
                param_hint="'--overviews'",
            )
    if kw["also"] and not raster:
        raise click.BadParameter(
            "--also writes rasters next to a DEM; add a raster output (-o dem.tif)",
            param_hint="'--also'",
        )
    also = kw["also"] or ()
    for name, given, used, what in (
        ("--z-factor", kw["z_factor"] is not None, {"slope", "hillshade"}, "slope or hillshade"),
        ("--azimuth", kw["azimuth"] is not None, {"hillshade"}, "hillshade"),
        ("--altitude", kw["altitude"] is not None, {"hillshade"}, "hillshade"),
        ("--slope-percent", kw["slope_percent"], {"slope"}, "slope"),
        ("--zero-for-flat", kw["zero_for_flat"], {"aspect"}, "aspect"),
    ):
        if given and not used.intersection(also):
            log.warning("%s only applies to --also %s; ignored", name, what)
    preview = kw["preview"]
    if preview is not None:
        if not raster:
            raise click.BadParameter(
                "--preview draws a DEM; add a raster output (-o dem.tif)", param_hint="'--preview'"
            )
        if os.path.splitext(preview)[1].lower() != ".png":
            raise click.BadParameter(
                f"{preview!r}: the quick-look is a .png file", param_hint="'--preview'"
            )
    if kw["contours"] is not None:
        from tinbuild.io.contours_out import contour_path

        vectors = [o for o in out if o["kind"] == "vector"]
        if not vectors:
            raise click.BadParameter(
                "contours are lines: add a vector output (.gpkg, .shp, .geojson, .fgb)",
                param_hint="'--contours'",
            )
        for o in vectors:
            if o["driver"] != "GPKG":  # single-layer formats: a sibling file
                o["contours_path"] = contour_path(o["path"])
                o["targets"] = o["targets"] + _targets(o["contours_path"], "vector", o["driver"])
        seen: dict[str, str] = {}
        for o in out:
            for t in o["targets"]:
                other = seen.setdefault(os.path.realpath(t), o["path"])
                if other != o["path"]:
                    raise click.BadParameter(
                        f"{t} would be written twice (for {other} and for {o['path']}): "
                        "--contours writes NAME_contours next to a .shp/.geojson/.fgb output",
                        param_hint="'-o' / '--output'",
                    )
    elif kw["contour_base"] is not None:
        log.warning("--contour-base only applies with --contours; ignored")
    if inputs.count("-") > 1:
        raise click.BadParameter("standard input (-) can be read only once", param_hint="INPUT")
    if not raster:
        dem_only = [
            name
            for name, given in (
                ("--res", kw["res"] is not None),
                ("--bounds", kw["bounds"] is not None),
                ("--tap", kw["tap"]),
                ("--like", kw["like"] is not None),
                ("--co", bool(kw["creation_options"])),
                ("--overviews", kw["overviews"]),
            )
            if given
        ]
        if dem_only:
            log.warning("%s only apply to a DEM output (.tif .asc); ignored", ", ".join(dem_only))

    # Inputs must exist (a missing file is a data error, exit 1, like `cat`).
    for path in inputs:
        if path == "-":
            continue
        if not os.path.exists(path):
            raise InputError(f"input file not found: {path}")
        if os.path.isdir(path):
            raise InputError(f"input is a folder, not a file: {path}")
    if kw["clip"] is not None and not os.path.isfile(kw["clip"]):
        raise InputError(f"--clip file not found: {kw['clip']}")
    for option, paths in (
        ("--breaklines", kw["breaklines"]),
        ("--soft-breaklines", kw["soft_breaklines"]),
    ):
        for path in paths:
            if not os.path.exists(path):
                raise InputError(f"{option} file not found: {path}")
            if os.path.isdir(path):
                raise InputError(f"{option} is a folder, not a file: {path}")

    # Outputs: not an input, folder writable, nothing clobbered without --overwrite.
    input_real = {os.path.realpath(p) for p in inputs if p != "-"}
    input_real |= {
        os.path.realpath(p)
        for p in (*kw["breaklines"], *kw["soft_breaklines"], kw["clip"])
        if p is not None
    }
    all_targets = [t for o in out for t in o["targets"]]
    for extra in (preview,):
        if extra is not None:
            if os.path.realpath(extra) in {os.path.realpath(t) for t in all_targets}:
                raise click.BadParameter("--preview cannot be an output", param_hint="'--preview'")
            all_targets.append(extra)
    report_path = kw["report_path"]
    if report_path is not None and report_path != "-":
        if os.path.realpath(report_path) in {os.path.realpath(t) for t in all_targets}:
            raise click.BadParameter("the report cannot be an output", param_hint="'--report'")
        all_targets.append(report_path)
    for target in all_targets:
        if os.path.realpath(target) in input_real:
            raise OutputError(f"{target} is also an input; choose another output name")
    checked = set()
    for target in all_targets:
        folder = os.path.dirname(os.path.abspath(target))
        if folder not in checked:
            _check_folder(target)
            checked.add(folder)
    _check_not_existing(all_targets, kw["overwrite"])

    crs = _validate_crs(kw["crs"], "'--crs'")
    to_crs = _validate_crs(kw["to_crs"], "'--to-crs'")
    show_progress = (not quiet) and sys.stderr.isatty()
    return {
        **kw,
        "inputs": inputs,
        "outputs": out,
        "crs_obj": crs,
        "to_crs_obj": to_crs,
        "show_progress": show_progress,
    }


def _read_clip(plan: dict, cloud):
    """The --clip area, in the points' CRS."""
    from tinbuild.crs import crs_equal, crs_label, reproject_xy
    from tinbuild.io.lines_in import read_clip_polygons

    clip_area, clip_crs = read_clip_polygons(plan["clip"])
    if clip_crs is not None and cloud.crs is not None and not crs_equal(clip_crs, cloud.crs):
        import shapely

        log.warning(
            "--clip %s is in %s; reprojected to the points' %s",
            plan["clip"],
            crs_label(clip_crs),
            crs_label(cloud.crs),
        )
        clip_area = shapely.transform(clip_area, lambda xy: reproject_xy(xy, clip_crs, cloud.crs))
    elif (clip_crs is None) != (cloud.crs is None):
        log.warning(
            "--clip %s is in %s and the points in %s: assuming the same coordinates",
            plan["clip"],
            crs_label(clip_crs),
            crs_label(cloud.crs),
        )
    return clip_area


def _read_breaklines(plan: dict, cloud) -> list:
    """The --breaklines / --soft-breaklines files, reprojected to the points' CRS."""
    from tinbuild.crs import crs_equal, crs_label, reproject_xy
    from tinbuild.io.lines_in import read_lines

    sets = []
    for option, kind, paths in (
        ("--breaklines", "hard", plan["breaklines"]),
        ("--soft-breaklines", "soft", plan["soft_breaklines"]),
    ):
        for path in paths:
            s = read_lines(path, kind)
            for message in s.warnings:
                log.warning("%s", message)
            if s.crs is None and plan["crs_obj"] is not None:
                # lines without a CRS of their own are in the points' input CRS (--crs)
                s.crs = plan["crs_obj"]
                log.info("%s %s has no CRS: taking --crs %s", option, path, crs_label(s.crs))
            if s.crs is not None and cloud.crs is not None and not crs_equal(s.crs, cloud.crs):
                log.warning(
                    "%s %s is in %s; reprojected to the points' %s",
                    option,
                    path,
                    crs_label(s.crs),
                    crs_label(cloud.crs),
                )
                for line in s.lines:
                    line[:, :2] = reproject_xy(line[:, :2], s.crs, cloud.crs)
            elif (s.crs is None) != (cloud.crs is None):
                log.warning(
                    "%s %s is in %s and the points in %s: assuming the same coordinates",
                    option,
                    path,
                    crs_label(s.crs),
                    crs_label(cloud.crs),
                )
            sets.append(s)
    return sets


def _run(plan: dict, written: list[str]) -> None:
    t_start = plan["t_start"]
    seconds: dict[str, float] = {}

    import numpy as np

    from tinbuild.crs import crs_label
    from tinbuild.errors import DegenerateInputError
    from tinbuild.io.readers import read_points
    from tinbuild.tin import triangulate
    from tinbuild.trim import trim

    progress = plan["progress"]
    guard = plan["guard"]
    stdin = None
    if "-" in plan["inputs"]:
        raw = getattr(sys.stdin, "buffer", sys.stdin)  # bytes: the readers detect encodings
        if raw.isatty():
            log.warning("reading points typed on the terminal (INPUT -); end them with Ctrl-D")
        with guard.at_once():
            stdin = io.BytesIO(raw.read())

    # --- read -------------------------------------------------------------------------------
    t0 = time.perf_counter()
    cloud = read_points(
        plan["inputs"],
        input_format=plan["input_format"],
        x=plan["x_col"],
        y=plan["y_col"],
        z=plan["z_col"],
        classes=list(plan["classes"]) if plan["classes"] else None,
        skip_bad_rows=plan["skip_bad_rows"],
        crs=plan["crs_obj"],
        to_crs=plan["to_crs_obj"],
        stdin=stdin,
    )
    seconds["read"] = time.perf_counter() - t0
    for message in cloud.warnings:
        log.warning("%s", message)
    xyz = cloud.xyz
    log.info(
        "read %d points from %d input(s) in %.2f s (%s)",
        len(xyz),
        len(plan["inputs"]),
        seconds["read"],
        crs_label(cloud.crs),
    )
    if len(xyz) < 3:
        raise DegenerateInputError(
            f"{len(xyz)} point(s) read from {', '.join(plan['inputs'])}: a TIN needs at least 3"
        )

    guard.check()
    # --- DEM grid: with --res or --like it is checked before triangulating (fail fast); the
    # default resolution needs the triangles (the area they cover), so it waits for them.
    raster_outputs = [o for o in plan["outputs"] if o["kind"] == "raster"]
    grid = None

    def make_grid(points_xy, triangles=None):
        from tinbuild.grid import GridSpec

        g = GridSpec.from_options(
            points_xy=points_xy,
            res=plan["res"],
            bounds=plan["bounds"],
            tap=plan["tap"],
            like=plan["like"],
            crs=cloud.crs,
            triangles=triangles,
        )
        log.info(
            "DEM grid: %d x %d cells of %g x %g, bounds %s",
            g.width,
            g.height,
            *g.res,
            " ".join(f"{v:.12g}" for v in g.bounds),
        )
        return g

    if raster_outputs and (plan["res"] is not None or plan["like"] is not None):
        grid = make_grid(xyz[:, :2])

    guard.check()
    clip_area = _read_clip(plan, cloud) if plan["clip"] is not None else None
    line_sets = _read_breaklines(plan, cloud)

    guard.check()
    # --- triangulate ------------------------------------------------------------------------
    t0 = time.perf_counter()
    n_input_points = len(xyz)
    if line_sets or clip_area is not None:
        from tinbuild.breaklines import assemble, clip_rings

        points_only = []

        def surface():
            """The TIN of the points alone (built once): the surface z of Z-less lines."""
            if not points_only:
                log.info("triangulating the points alone (the surface of lines without Z)")
                points_only.append(
                    triangulate(xyz, duplicates=plan["duplicates"], tolerance=plan["tolerance"])
                )
            return points_only[0]

        duplicates = plan["duplicates"]
        if duplicates == "error":
            # the rule is about the points: line vertices on points or shared by lines merge
            surface()
            duplicates = "first"

        asm = assemble(
            xyz,
            line_sets,
            z_mode=plan["breakline_z"],
            surface=surface,
            extra_soft=clip_rings(clip_area) if clip_area is not None else (),
        )
        for message in asm.warnings:
            log.warning("%s", message)
        guard.check()
        tin = triangulate(
            asm.points,
            duplicates=duplicates,
            tolerance=plan["tolerance"],
            segments=asm.segments,
            segment_kinds=asm.kinds,
        )
        st = tin.stats
        log.info(
            "breaklines: %d line(s), %d vertices, %d segments -> %d constrained edges "
            "(%d split at points, %d overlaps, %d crossing points, %d zero-length dropped) "
            "in %.2f s",
            asm.lines_in,
            asm.vertices,
            st.segments_in,
            st.constrained_edges,
            st.segment_splits_at_points,
            st.segment_overlaps,
            st.crossing_points,
            st.segments_zero_length,
            st.seconds_constrain,
        )
        point_dups = n_input_points - len(np.unique(tin.point_of_input[:n_input_points]))
        # the nodes' input_id names input points only: breakline vertices (rows after the
        # points) are -1 like the crossing points
        tin.input_index = np.where(tin.input_index >= n_input_points, -1, tin.input_index).astype(
            np.int32
        )
    else:
        tin = triangulate(xyz, duplicates=plan["duplicates"], tolerance=plan["tolerance"])
        point_dups = tin.n_duplicates
    t_triangulate = time.perf_counter() - t0
    if point_dups:
        log.warning(
            "merged %d duplicate point(s) (--duplicates %s%s)",
            point_dups,
            plan["duplicates"],
            f", --tolerance {plan['tolerance']:g}" if plan["tolerance"] else "",
        )
    n_triangles = len(tin.triangles)
    log.debug("triangulation statistics: %s", tin.stats.as_dict())
    log.info(
        "triangulated %d points into %d triangles in %.2f s",
        len(tin.points),
        n_triangles,
        t_triangulate,
    )

    guard.check()
    if plan["verify"]:
        t0 = time.perf_counter()
        tin.verify()
        seconds["verify"] = time.perf_counter() - t0
        log.info("verified: the TIN is valid and Delaunay (%.2f s)", seconds["verify"])

    guard.check()
    if raster_outputs and grid is None:
        grid = make_grid(tin.points[:, :2], tin.triangles)

    # --- trim -------------------------------------------------------------------------------
    t0 = time.perf_counter()
    keep = None
    trim_report = None
    if plan["max_edge"] is not None or clip_area is not None:
        keep, trim_report = trim(
            tin.points,
            tin.triangles,
            tin.neighbors,
            max_edge=plan["max_edge"],
            clip=clip_area,
            clip_constrained=clip_area is not None,
        )
        if trim_report.max_edge_auto:
            log.info("--max-edge auto: %g", trim_report.max_edge)
        log.info(
            "trimmed %d triangle(s) by --max-edge, %d by --clip; %d kept",
            trim_report.removed_max_edge,
            trim_report.removed_clip,
            trim_report.kept,
        )
        if trim_report.kept == 0:
            raise InputError("no triangle is left after --max-edge / --clip")
    seconds["trim"] = time.perf_counter() - t0

    guard.check()
    # --- contours (before any output: a bad interval writes nothing) ------------------------
    contours = None
    if plan["contours"] is not None:
        from tinbuild.contours import contour_lines

        t0 = time.perf_counter()
        base = plan["contour_base"] if plan["contour_base"] is not None else 0.0
        contours = contour_lines(tin, plan["contours"], base=base, keep=keep)
        seconds["contours"] = time.perf_counter() - t0
        log.info(
            "traced %d contour line(s) (%d closed) at %d level(s) in %.2f s",
            len(contours),
            int(np.count_nonzero(contours.closed)),
            len(contours.levels),
            seconds["contours"],
        )

    guard.check()
    # --- write ------------------------------------------------------------------------------
    if any(o["kind"] == "landxml" for o in plan["outputs"]):
        # A CRS that LandXML cannot describe (degrees) fails before any output is written.
        from tinbuild.io.landxml import landxml_units

        landxml_units(cloud.crs)
    write_info = []
    attributes_s = 0.0
    rasterize_s = 0.0
    write_s = 0.0
    crs = cloud.crs
    derived_options = None
    if plan["also"]:
        from tinbuild.derived import DerivedOptions

        derived_options = DerivedOptions(
            z_factor=1.0 if plan["z_factor"] is None else plan["z_factor"],
            azimuth=315.0 if plan["azimuth"] is None else plan["azimuth"],
            altitude=45.0 if plan["altitude"] is None else plan["altitude"],
            percent=plan["slope_percent"],
            zero_for_flat=plan["zero_for_flat"],
        )
        geographic = grid is not None and grid.crs is not None and grid.crs.is_geographic
        if geographic and plan["z_factor"] is None and {"slope", "hillshade"} & set(plan["also"]):
            log.warning(
                "the DEM is in degrees: slope and hillshade take the elevations in degrees too; "
                "give --z-factor (about 0.000009 for elevations in metres, 1/111120)"
            )
    # DEMs first: their writer refuses bad creation options before writing anything, so a
    # mistake there does not leave a vector output of the same run behind.
    ordered = sorted(plan["outputs"], key=lambda o: o["kind"] != "raster")
    for o in ordered:
        guard.check()
        t0 = time.perf_counter()
        if o["kind"] in ("landxml", "mesh"):
            if o["kind"] == "landxml":
                from tinbuild.io.landxml import write_landxml as writer

                fmt = {}
            else:
                from tinbuild.io.mesh import write_mesh as writer

                fmt = {"fmt": o["driver"]}
            info = writer(
                o["path"],
                tin,
                keep=keep,
                crs=crs,
                overwrite=plan["overwrite"],
                progress=progress(f"writing {o['path']}"),
                **fmt,
            )
        elif o["kind"] == "vector":
            from tinbuild.io.vector_out import write_tin

            extra = []
            sibling = contextlib.nullcontext()
            if contours is not None:
                from tinbuild.io import contours_out

                if o.get("contours_path") is None:
                    extra.append(contours_out.contour_layer(contours))
                else:  # renamed into place together with the TIN, or not at all
                    sibling = contours_out.contours_file(
                        o["contours_path"],
                        contours,
                        crs=crs,
                        driver=o["driver"],
                        overwrite=plan["overwrite"],
                    )
            with sibling:
                info = write_tin(
                    o["path"],
                    tin,
                    keep=keep,
                    crs=crs,
                    driver=plan["driver"] and o["driver"],
                    overwrite=plan["overwrite"],
                    progress=progress(f"writing {o['path']}"),
                    extra_layers=extra,
                )
            if contours is not None:
                info = dict(info or {})
                info["contours"] = {
                    "where": o.get("contours_path") or f"{o['path']} layer contours",
                    "lines": len(contours),
                    "closed": int(np.count_nonzero(contours.closed)),
                    "levels": len(contours.levels),
                    "vertices": len(contours.xy),
                    "seconds": seconds["contours"],
                }
            if plan["qgis_style"]:
                info = dict(info or {})
                try:
                    info["styles"] = _write_tin_style(o["path"], tin, keep, plan["overwrite"])
                except BaseException:
                    written.append(o["path"])  # the TIN itself is complete
                    raise
        else:
            from tinbuild.io.raster_out import write_dem

            info = write_dem(
                o["path"],
                tin,
                grid,
                keep=keep,
                nodata=plan["nodata"],
                dtype=plan["dtype"],
                driver=plan["driver"] and o["driver"],
                creation_options=plan["creation_options"],
                overviews=plan["overviews"],
                overwrite=plan["overwrite"],
                progress=progress(f"writing {o['path']}"),
                derived=plan["also"] or (),
                derived_options=derived_options,
                qgis_style=plan["qgis_style"],
            )
        elapsed = time.perf_counter() - t0
        info = dict(info or {})
        inner = info.get("seconds") or {}
        a_s = float(inner.get("attributes", 0.0))
        r_s = float(inner.get("rasterize", 0.0))
        attributes_s += a_s
        rasterize_s += r_s
        write_s += elapsed - a_s - r_s
        written.append(o["path"])
        if o.get("contours_path") is not None:
            written.append(o["contours_path"])
        files = [os.path.abspath(t) for t in o["targets"] if os.path.exists(t)]
        write_info.append(
            {"path": o["path"], "kind": o["kind"], "driver": o["driver"], "files": files, **info}
        )
        log.info("wrote %s in %.2f s", o["path"], elapsed)
        log.debug("%s: %s", o["path"], info)
    if plan["preview"] is not None:
        guard.check()
        from tinbuild.io.raster_out import write_preview

        t0 = time.perf_counter()
        dem = next(o["path"] for o in ordered if o["kind"] == "raster")
        info = write_preview(dem, plan["preview"], overwrite=plan["overwrite"])
        write_s += time.perf_counter() - t0
        written.append(plan["preview"])
        write_info.append({"kind": "preview", "driver": "PNG", "dem": dem, **info})
        log.info("wrote the quick-look %s of %s", plan["preview"], dem)
    seconds["attributes"] = attributes_s
    seconds["rasterize"] = rasterize_s
    seconds["write"] = write_s

    guard.check()
    # --- report -----------------------------------------------------------------------------
    seconds["total"] = time.perf_counter() - t_start
    if plan["report_path"] is not None:
        from tinbuild.cli.report import build_report, report_text, write_report

        report = build_report(
            plan=plan,
            cloud=cloud,
            tin=tin,
            keep=keep,
            trim_report=trim_report,
            outputs=write_info,
            seconds=seconds,
            warnings=plan["warnings"],
        )
        if plan["report_path"] == "-":
            click.echo(report_text(report), nl=False)  # the only thing on stdout
        else:
            write_report(plan["report_path"], report)
            written.append(plan["report_path"])
    kept = n_triangles if keep is None else int(np.count_nonzero(keep))
    log.info(
        "done: %d points, %d triangles written to %s in %.2f s",
        len(tin.points),
        kept,
        ", ".join(o["path"] for o in plan["outputs"]),
        seconds["total"],
    )


def _write_tin_style(path: str, tin, keep, overwrite: bool) -> list[str]:
    """The QGIS style of a vector TIN: a graduated ramp on ``z_mean`` of the written triangles."""
    import numpy as np

    from tinbuild.io.qml import qml_path, vector_style, write_style

    triangles = tin.triangles if keep is None else tin.triangles[keep]
    z = np.ascontiguousarray(tin.points[:, 2])[triangles]
    z_mean = (z[:, 0] + z[:, 1] + z[:, 2]) / 3.0  # as tinbuild.attributes
    z_mean = z_mean[np.isfinite(z_mean)]
    if z_mean.size == 0:
        log.warning("%s has no elevations: no QGIS style written for it", path)
        return []
    target = qml_path(path)
    write_style(target, vector_style(float(z_mean.min()), float(z_mean.max())), overwrite=overwrite)
    log.info("wrote the QGIS style %s", target)
    return [target]


def main(argv=None):
    """Console entry point (``tinbuild = tinbuild.cli.main:main``)."""
    return cli.main(args=argv, prog_name="tinbuild")


if __name__ == "__main__":  # pragma: no cover
    main()
