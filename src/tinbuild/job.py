"""One run of tinbuild, described: :class:`Job` (frozen, typed, no click in it).

The fields are the command's long options with ``_`` for ``-`` (``max_edge`` is ``--max-edge``,
``co`` the ``--co`` creation options, ``report`` the ``--report`` file), plus ``points`` (an
in-memory (n, 3) array instead of input files) and ``stdin`` (what ``-`` reads). Values are
normalised when the Job is made (lists become tuples, ``res=1`` becomes ``(1.0, 1.0)``);
:meth:`Job.validate` does every check that needs no data -- before anything is read -- and
returns the :class:`Plan`: the writers of the outputs, the warnings, the parsed CRSs.

Errors name the parameter: :class:`~tinbuild.errors.ParameterError` (a usage error: the command
exits 2 and names the option), :class:`~tinbuild.errors.InputError` (an input that does not
exist) and :class:`~tinbuild.errors.OutputError` (an output that cannot be written).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, fields
from typing import Any

from tinbuild import formats
from tinbuild.errors import InputError, OutputError, ParameterError, opt, render

__all__ = ["Job", "Plan"]

_CHOICES = {
    "duplicates": formats.DUPLICATE_RULES,
    "breakline_z": ("line", "surface"),
    "dtype": ("float32", "float64"),
    "input_format": formats.INPUT_FORMATS,
    "returns": ("all", "first", "last"),
    "kernels": ("auto", "numba", "python"),
}


def _number(name: str, value, *, positive=False, minimum=None, maximum=None) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ParameterError(name, f"{opt(name)}: {value!r} is not a number") from None
    if not math.isfinite(number):
        raise ParameterError(name, f"{opt(name)} must be a finite number, not {value!r}")
    if positive and not number > 0:
        raise ParameterError(name, f"{opt(name)}: {value!r} must be a positive, finite number")
    if (minimum is not None and number < minimum) or (maximum is not None and number > maximum):
        raise ParameterError(
            name, f"{opt(name)} must be in [{minimum:g}, {maximum:g}], not {value!r}"
        )
    return number


def _names(value) -> tuple:
    if value is None:
        return ()
    if isinstance(value, (str, os.PathLike)):
        return (os.fspath(value),)
    return tuple(os.fspath(v) if isinstance(v, os.PathLike) else v for v in value)


def _pair(name: str, value):
    if value is None:
        return None
    vals = [value] if isinstance(value, (int, float)) else list(value)
    if len(vals) not in (1, 2):
        raise ParameterError(
            name, f"give one value (square cells) or two (x and y), not {len(vals)}"
        )
    xy = [_number(name, v, positive=True) for v in vals]
    return (xy[0], xy[-1])


def _box(name: str, value):
    """``bounds``, ``core``, ``window``: four finite numbers, left < right and bottom < top."""
    if value is None:
        return None
    try:
        vals = [_number(name, v) for v in value]
    except TypeError:
        raise ParameterError(name, f"{opt(name)} takes four numbers, not {value!r}") from None
    if len(vals) != 4:
        raise ParameterError(name, f"{opt(name)} takes four values, got {len(vals)}")
    left, bottom, right, top = vals
    if not (left < right and bottom < top):
        raise ParameterError(
            name,
            f"need left < right and bottom < top, got {left:g} {bottom:g} {right:g} {top:g}",
        )
    return tuple(vals)


def _classes(value):
    if value is None or value == ():
        return None
    if isinstance(value, str) and value.strip().lower() == "all":
        return "all"
    parts = str(value).split(",") if isinstance(value, str) else list(value)
    try:
        codes = tuple(sorted({int(p) for p in parts}))
    except (TypeError, ValueError):
        raise ParameterError("classes", f"{value!r} is not a list of LAS class numbers") from None
    if any(not 0 <= c <= 255 for c in codes):
        raise ParameterError("classes", f"LAS class numbers run from 0 to 255, not {value!r}")
    return codes or None


def _also(value) -> tuple:
    if not value:
        return ()
    parts = value.split(",") if isinstance(value, str) else list(value)
    names = [str(p).strip().lower() for p in parts if str(p).strip()]
    bad = [n for n in names if n not in formats.DERIVED_NAMES]
    if bad or not names:
        raise ParameterError(
            "also",
            f"unknown derived raster {bad[0] if bad else ''!r}; choose from "
            f"{', '.join(formats.DERIVED_NAMES)}",
        )
    return tuple(n for n in formats.DERIVED_NAMES if n in names)


def _co(value) -> dict:
    if not value:
        return {}
    if isinstance(value, str):  # one NAME=VALUE, not a sequence of one-letter options
        value = [value]
    items = value.items() if isinstance(value, dict) else value
    out: dict[str, str] = {}
    for item in items:
        name, val = item if isinstance(item, tuple) else str(item).partition("=")[::2]
        name, val = str(name).strip().upper(), str(val).strip()
        if not name or not val:
            raise ParameterError(
                "co", f"{item!r} is not of the form NAME=VALUE (e.g. COMPRESS=LZW)"
            )
        if name in out and out[name] != val:
            raise ParameterError("co", f"{name} given twice ({out[name]!r} and {val!r})")
        out[name] = val
    return out


def _length_or_auto(name: str, value):
    """``max_edge`` / ``concavity``: None, ``"auto"`` or a positive length."""
    if value is None or value == "auto":
        return value
    if isinstance(value, str) and value.strip().lower() == "auto":
        return "auto"
    return _number(name, value, positive=True)


def _nodata(value) -> float:
    if isinstance(value, str) and value.strip().lower() == "nan":
        return math.nan
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ParameterError("nodata", f"{value!r} is neither a number nor 'nan'") from None
    if math.isinf(number):
        raise ParameterError("nodata", "the nodata value must be finite or 'nan'")
    return number


def _value(value):
    """``value``: a dimension, column or attribute name, or a 1-based column number."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (str, int)) or not str(value).strip():
        raise ParameterError(
            "value", f"{opt('value')} names a dimension, column or attribute, not {value!r}"
        )
    return str(value).strip()


def _check_value(job, plan) -> None:
    """What ``value`` cannot do: points given as an array, breaklines (their vertices carry z
    only); LandXML and meshes keep the geometry's z (a warning)."""
    if job.points is not None:
        raise ParameterError(
            "value",
            f"{opt('value')} names a dimension or column of the input files; with points "
            "given as an array, put the value in their z",
        )
    for name in ("breaklines", "soft_breaklines"):
        if getattr(job, name):
            raise ParameterError(
                "value",
                f"{opt('value')} cannot be combined with {opt(name)}: breakline vertices carry "
                "a z, not the value",
            )
    z_only = [o.path for o in plan.outputs if o.kind in ("landxml", "mesh", "dxf")]
    if z_only:
        plan.warn(
            f"{', '.join(z_only)}: LandXML, mesh and DXF outputs hold the TIN's z, not "
            f"{opt('value')} {job.value}"
        )


def _base(value):
    """``base``: None, a finite level (a number, or text that is one) or a raster file's path."""
    if value is None:
        return None
    if isinstance(value, bool):
        raise ParameterError("base", f"{opt('base')} is a level or a raster file, not {value!r}")
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    if not isinstance(value, str):
        return _number("base", value)
    text = value.strip()
    try:
        level = float(text)
    except ValueError:
        if not text:
            raise ParameterError(
                "base", f"{opt('base')} is a level or a raster file, not ''"
            ) from None
        return value  # a path: checked by validate()
    if not math.isfinite(level):
        raise ParameterError("base", f"{opt('base')} must be a finite level, not {value!r}")
    return level


def _field_name(name: str, value):
    if value is None:
        return None
    if not isinstance(value, str) or not value.strip():
        raise ParameterError(name, f"{opt(name)} names an attribute, not {value!r}")
    return value.strip()


def _check_hydro(job) -> None:
    """What ``flatten``, ``flatten_z``, ``base``, ``volume_areas`` and ``also dz`` need."""
    if job.flatten_z is not None and job.flatten is None:
        raise ParameterError(
            "flatten_z", f"{opt('flatten_z')} names an attribute of the {opt('flatten')} polygons"
        )
    if job.flatten is not None and job.value is not None:
        raise ParameterError(
            "flatten",
            f"{opt('flatten')} flattens elevations; it cannot be combined with {opt('value')}",
        )
    if job.base is None:
        if job.volume_areas is not None:
            raise ParameterError("volume_areas", f"{opt('volume_areas')} gives the volume of "
                                 f"each polygon against {opt('base')} LEVEL|RASTER: give "
                                 "it")  # fmt: skip
        if "dz" in job.also:
            raise ParameterError("also", f"{opt('also')} dz is the DEM minus {opt('base')} "
                                 "LEVEL|RASTER: give it")  # fmt: skip


def _whole(name: str, value, least: int) -> int | None:
    """A whole number >= ``least`` (``band``, ``max_points``), or None."""
    if value is None:
        return None
    if isinstance(value, bool):
        raise ParameterError(name, f"{opt(name)} is a whole number, not {value!r}")
    number = _number(name, value)
    if number != int(number) or number < least:
        raise ParameterError(name, f"{opt(name)} must be a whole number >= {least}, not {value!r}")
    return int(number)


def _simplify_fields(job, put) -> None:
    """``band``, ``z_tolerance``, ``max_points`` normalised."""
    put("band", _whole("band", job.band, 1))
    put("max_points", _whole("max_points", job.max_points, 3))
    if job.z_tolerance is not None:
        put("z_tolerance", _number("z_tolerance", job.z_tolerance, positive=True))


def _points(value):
    if value is None:
        return None
    import numpy as np

    xyz = np.asarray(value, dtype=np.float64)
    if xyz.ndim != 2 or xyz.shape[1] not in (2, 3):
        raise ParameterError("points", f"points must be an (n, 3) or (n, 2) array, not {xyz.shape}")
    return xyz


@dataclass(frozen=True, eq=False)
class Job:
    """One run: what to read, how to build the TIN, what to write. See the README's "From Python".

    Examples
    --------
    >>> job = Job(inputs=["sample_data/meuse.csv"], outputs=["tin.gpkg", "dem.tif"], res=50)
    """

    inputs: tuple = ()
    outputs: tuple = ()
    points: Any = None  # (n, 3) or (n, 2) array instead of input files
    stdin: Any = None  # what input "-" reads: bytes, a binary stream or a callable giving bytes
    overwrite: bool = False
    driver: str | None = None
    input_format: str | None = None
    x: str | None = None
    y: str | None = None
    z: str | None = None
    value: str | None = None  # build the surface from this dimension / column, not from z
    layer: str | None = None  # the layer of vector inputs with several
    classes: Any = None  # None: noise (7, 18), withheld and overlap points left out; "all"
    returns: str = "all"  # LAS returns kept: all, first, last
    skip_bad_rows: bool = False
    crs: Any = None
    to_crs: Any = None
    duplicates: str = "first"
    tolerance: float = 0.0
    max_edge: Any = None  # drop every triangle with a 2D side longer than this (or "auto")
    concavity: Any = None  # peel triangles with a long side from the outside in (or "auto")
    clip: str | None = None
    breaklines: tuple = ()
    soft_breaklines: tuple = ()
    breakline_z: str = "line"
    # hydro-flattening and volumes (issue 24; tinbuild.flatten, tinbuild.volume)
    flatten: str | None = None  # water polygons: flat inside, the shoreline a hard breakline
    flatten_z: str | None = None  # the attribute of the flatten polygons holding their level
    base: Any = None  # a level (number) or a raster file: cut and fill volumes against it
    volume_areas: str | None = None  # polygons (stockpiles, pits): one volume each, with base
    contours: float | None = None
    contour_base: float | None = None
    report: str | None = None
    verify: bool = False
    res: Any = None
    bounds: Any = None
    tap: bool = False
    like: str | None = None
    dtype: str = "float32"
    nodata: Any = -9999.0
    co: Any = field(default_factory=dict)
    overviews: bool = False
    preview: str | None = None
    also: Any = ()
    z_factor: float | None = None
    azimuth: float | None = None
    altitude: float | None = None
    slope_percent: bool = False
    zero_for_flat: bool = False
    qgis_style: bool = False
    max_grid_cells: int = 2**32  # a DEM grid beyond this many cells is refused before the work
    skip_existing: bool = False  # every output there already: do nothing (a rerun after a crash)
    core: Any = None  # (xmin, ymin, xmax, ymax): write only this tile's part (tinbuild.ownership)
    window: Any = None  # (xmin, ymin, xmax, ymax): read only the points inside it
    threads: int | None = None  # triangulation threads: None (automatic), 1 or 2
    # True (Python callers): the Result keeps the points read and the whole Tin. False (the
    # command): the run frees them as soon as no later step needs them (tinbuild.pipeline.Result)
    keep_data: bool = True
    # "auto": each step runs its kernels as plain Python when it is small and numba is not
    # loaded yet (tinbuild._jit.python_for), else compiled; "numba": always compiled (to warm
    # the numba cache with a small job); "python": always plain Python
    kernels: str = "auto"
    # rasters in, simplified TINs out (tinbuild.simplification)
    band: int | None = None  # the band of raster inputs (1-based; None: 1)
    z_tolerance: float | None = None  # keep few points: each input point within this of the TIN
    max_points: int | None = None  # keep the N most important points (greedy insertion order)

    def __post_init__(self):
        def put(name, value):
            object.__setattr__(self, name, value)

        for name in ("inputs", "outputs", "breaklines", "soft_breaklines"):
            put(name, _names(getattr(self, name)))
        for name in ("clip", "like", "report", "preview", "flatten", "volume_areas"):
            value = getattr(self, name)
            put(name, os.fspath(value) if isinstance(value, os.PathLike) else value)
        for name, choices in _CHOICES.items():
            value = getattr(self, name)
            if value is None:
                continue
            value = str(value).lower()
            if value not in choices:
                raise ParameterError(
                    name, f"{opt(name)} must be one of {', '.join(choices)}, not {value!r}"
                )
            put(name, value)
        put("points", _points(self.points))
        put("value", _value(self.value))
        put("base", _base(self.base))
        put("flatten_z", _field_name("flatten_z", self.flatten_z))
        put("res", _pair("res", self.res))
        for name in ("bounds", "core", "window"):
            put(name, _box(name, getattr(self, name)))
        if self.core is not None and self.window is not None:
            from tinbuild.ownership import inside

            if not inside(self.core, self.window):
                raise ParameterError(
                    "window", f"the {opt('window')} must contain the {opt('core')}"
                )
        if self.threads not in (None, 1, 2):
            raise ParameterError(
                "threads", f"{opt('threads')} is 1, 2 or None, not {self.threads!r}"
            )
        put("classes", _classes(self.classes))
        put("also", _also(self.also))
        put("co", _co(self.co))
        for name in ("max_edge", "concavity"):
            put(name, _length_or_auto(name, getattr(self, name)))
        put("nodata", _nodata(self.nodata))
        put("tolerance", _number("tolerance", self.tolerance, minimum=0.0, maximum=math.inf))
        for name in ("contours", "z_factor"):
            if getattr(self, name) is not None:
                put(name, _number(name, getattr(self, name), positive=True))
        for name in ("contour_base", "azimuth"):
            if getattr(self, name) is not None:
                put(name, _number(name, getattr(self, name)))
        cells = _number("max_grid_cells", self.max_grid_cells, positive=True)
        if cells != int(cells):
            raise ParameterError(
                "max_grid_cells", f"{opt('max_grid_cells')} must be a whole number"
            )
        put("max_grid_cells", int(cells))
        if self.altitude is not None:
            put("altitude", _number("altitude", self.altitude, minimum=0.0, maximum=90.0))
        _simplify_fields(self, put)

    def replace(self, **changes) -> Job:
        """A copy with some fields changed (a tile's outputs and bounds, say)."""
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        values.update(changes)
        return Job(**values)

    def validate(self, warn=None, names=None, *, real_inputs=None) -> Plan:
        """Every check that needs no data, in a fixed order; the :class:`Plan` of the run.

        ``warn(message)`` is told each warning as it is found (options that do not apply), with
        the parameters named by ``names(param)`` (default: their Python names).
        ``real_inputs``: :func:`real_input_paths` of this job's inputs, already checked (the
        tiles of a batch share their inputs: each tile checked every one, 100 x 100 files).
        Raises :class:`ParameterError`, :class:`InputError` or :class:`OutputError`.
        """
        from tinbuild.outputs import plan_outputs

        plan = Plan(job=self, tell=warn, names=names)
        if not self.outputs:
            raise ParameterError("outputs", "no output given")
        if (self.points is None) == (not self.inputs):
            raise ParameterError(
                "inputs", "give inputs (files) or points (an array), not both or none"
            )
        if "-" in self.inputs and self.stdin is None:
            raise ParameterError(
                "stdin", "input - reads stdin: give what it holds (bytes, a stream)"
            )
        plan.outputs = plan_outputs(self, plan.warn)
        if self.value is not None:
            _check_value(self, plan)
        _check_hydro(self)
        if self.value is not None and (self.z_tolerance is not None or self.max_points is not None):
            name = "z_tolerance" if self.z_tolerance is not None else "max_points"
            raise ParameterError(
                name,
                f"{opt(name)} cannot be combined with {opt('value')} yet: the points are "
                "chosen by their z",
            )
        if self.skip_existing:
            if self.overwrite:
                raise ParameterError(
                    "skip_existing",
                    f"{opt('skip_existing')} and {opt('overwrite')} exclude each other",
                )
            if _all_exist(plan):
                plan.skip = True
                return plan
        if real_inputs is None:
            _check_inputs(self)
            real_inputs = real_input_paths(self)
        _check_targets(self, plan, real_inputs)
        plan.crs = _parse_crs(self.crs, "crs")
        plan.to_crs = _parse_crs(self.to_crs, "to_crs")
        return plan


@dataclass(eq=False)
class Plan:
    """What :meth:`Job.validate` found: the writers, the warnings, the parsed CRSs."""

    job: Job
    outputs: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    crs: Any = None
    to_crs: Any = None
    skip: bool = False  # skip_existing found every output: nothing to do
    tell: Any = None
    names: Any = None

    def warn(self, message: str) -> None:
        self.warnings.append(render(message))
        if self.tell is not None:
            self.tell(render(message, self.names))

    @property
    def targets(self) -> list[str]:
        return [t for o in self.outputs for t in o.targets()]


def _all_exist(plan: Plan) -> bool:
    """Whether every product of every output exists; some but not all is an error naming them."""
    products = [p for o in plan.outputs for p in o.products()]
    there = [p for p in products if os.path.exists(p)]
    if there and len(there) < len(products):
        missing = [p for p in products if p not in there]
        raise OutputError(
            f"{', '.join(there)} already exist(s) but {', '.join(missing)} not: "
            f"{opt('skip_existing')} skips a run only when every output is there; use "
            f"{opt('overwrite')} to redo it"
        )
    return bool(there)


def _check_inputs(job: Job) -> None:
    """Inputs must exist (a missing file is a data error, like ``cat``)."""
    for path in job.inputs:
        if path == "-":
            continue
        if not os.path.exists(path):
            raise InputError(f"input file not found: {path}", param="inputs")
        if os.path.isdir(path):
            raise InputError(f"input is a folder, not a file: {path}", param="inputs")
    if job.clip is not None and not os.path.isfile(job.clip):
        raise InputError(f"{opt('clip')} file not found: {job.clip}", param="clip")
    for name in ("breaklines", "soft_breaklines"):
        for path in getattr(job, name):
            if not os.path.exists(path):
                raise InputError(f"{opt(name)} file not found: {path}", param=name)
            if os.path.isdir(path):
                raise InputError(f"{opt(name)} is a folder, not a file: {path}", param=name)
    for name in ("flatten", "volume_areas"):
        path = getattr(job, name)
        if path is not None and not os.path.isfile(path):
            what = "is a folder, not a file" if os.path.isdir(path) else "file not found"
            raise InputError(f"{opt(name)} {what}: {path}", param=name)
    if isinstance(job.base, str) and not os.path.isfile(job.base):
        raise ParameterError(
            "base",
            f"{opt('base')} {job.base!r} is neither a number (a level) nor a raster file that "
            "exists",
        )


def real_input_paths(job: Job) -> frozenset:
    """The real paths of every file ``job`` reads (inputs, breaklines, clip, flatten, base ...)."""
    real = os.path.realpath
    inputs = {real(p) for p in job.inputs if p != "-"}
    base = job.base if isinstance(job.base, str) else None
    others = (*job.breaklines, *job.soft_breaklines, job.clip, job.flatten, job.volume_areas, base)
    inputs |= {real(p) for p in others if p is not None}
    return frozenset(inputs)


def _check_targets(job: Job, plan: Plan, inputs: frozenset) -> None:
    """Outputs: not an input, folder writable, nothing clobbered without ``overwrite``."""
    real = os.path.realpath
    targets = plan.targets
    if job.report is not None and job.report != "-":
        if real(job.report) in {real(t) for t in targets}:
            raise ParameterError("report", "the report cannot be an output")
        targets.append(job.report)
    from tinbuild.io.write.atomic import check_replaceable

    for target in targets:
        if real(target) in inputs:
            raise OutputError(f"{target} is also an input; choose another output name")
        check_replaceable(target)  # a device, FIFO, socket or folder: never, overwrite or not
    checked = set()
    for target in targets:
        folder = os.path.dirname(os.path.abspath(target))
        if folder not in checked:
            check_folder(target)
            checked.add(folder)
    if not job.overwrite:
        for target in targets:
            if os.path.lexists(target):
                raise OutputError(f"{target} already exists; use {opt('overwrite')} to replace it")


def check_folder(path: str) -> None:
    """The folder of ``path`` exists and a file can really be made in it."""
    import tempfile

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


def _parse_crs(value, name: str):
    """pyproj's CRS of ``crs`` / ``to_crs``; a text's facts kept on disk (``tinbuild.crs.
    cached_crs``: a later run with the same ``--crs`` needs no pyproj for them)."""
    if value is None:
        return None
    from tinbuild.crs import cached_crs

    known = cached_crs(value) if isinstance(value, str) else None
    if known is not None:
        return known
    import pyproj

    if isinstance(value, pyproj.CRS):
        return value
    try:
        crs = pyproj.CRS.from_user_input(value)
    except pyproj.exceptions.CRSError as exc:
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise ParameterError(
            name, f"{value!r} is not a CRS that pyproj understands ({reason})"
        ) from None
    return cached_crs(value, crs) if isinstance(value, str) else crs
