"""Coordinate reference systems: parsing, comparison, sanity checks and reprojection (pyproj).

A CRS read from a file's definition (a ``.prj`` sidecar: :func:`parse_known_crs`) is a
:class:`KnownCRS`: the facts a run asks of it (label, units, kind, area of use, WKT) were found by
pyproj once and kept on disk (:mod:`tinbuild.crs_cache`), so a later run with the same definition
imports pyproj only when it needs more (a reprojection, a warning's wording).

Every function turns pyproj's exceptions into :class:`tinbuild.errors.CRSError` with a one-line
message that quotes the offending value. Checks that only *suspect* a problem (coordinates
outside the CRS's area of use, degrees) return a warning string instead of raising.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import numpy as np

from tinbuild.errors import CRSError, opt

# pyproj is imported on first need (_pyproj()): a run whose points have no CRS never imports it.
CRS = Transformer = WktVersion = _ProjCRSError = ProjError = None

__all__ = [
    "area_of_use_warning",
    "crs_equal",
    "crs_label",
    "crs_to_esri_wkt",
    "horizontal_crs",
    "horizontal_unit",
    "KnownCRS",
    "cached_crs",
    "looks_like_degrees",
    "parse_crs",
    "parse_known_crs",
    "reproject_xy",
]

# Degrees of slack around a CRS's area of use before we call the data "outside" it. The areas in
# the EPSG database are generous bounding boxes, but a mislabelled unit (feet read as metres) or a
# wrong zone moves the data by far more than this.
AREA_MARGIN_DEG = 1.0

_US_FOOT = 1200.0 / 3937.0
_FOOT = 0.3048

#: the CRS's definition -> its authority matches of confidence >= _LOWEST, best first.
#: Identifying a CRS that names no authority (an ESRI WKT) searches PROJ's database: 0.02-0.35 s
#: a call, paid by every label (confidence 100), comparison (90) and area-of-use check (70) --
#: and by every tile of a batch. The answer depends on the definition only, and one search
#: answers every confidence: ``to_authority(min_confidence=m)`` is the first match >= m.
_AUTHORITY: dict = {}
_LOWEST = 70


def _authority(crs: CRS, min_confidence: int):
    """``crs.to_authority(min_confidence=...)``, searched once per definition and process."""
    if min_confidence < _LOWEST:
        return crs.to_authority(min_confidence=min_confidence)
    if crs.srs not in _AUTHORITY:
        if len(_AUTHORITY) > 256:
            _AUTHORITY.clear()
        _AUTHORITY[crs.srs] = crs.list_authority(min_confidence=_LOWEST)
    for match in _AUTHORITY[crs.srs]:
        if match.confidence >= min_confidence:
            return match.auth_name, match.code
    return None


@functools.lru_cache(maxsize=64)
def _from_authority(auth_name: str, code: str) -> CRS:
    return CRS.from_authority(auth_name, code)


#: the CRS's definition -> the transformer to its geodetic CRS (:func:`_to_lonlat`).
_TO_LONLAT: dict = {}


def _to_lonlat(crs: CRS):
    """The transformer from ``crs`` to its geodetic CRS (always_xy), once per definition. Built
    from the authority's definition when PROJ finds one equivalent (confidence 100): from an
    ESRI WKT, building it searches PROJ's database again (0.06-0.08 s, three times with the
    unit hints of the area-of-use check); from the code it takes 1 ms."""
    if crs.srs not in _TO_LONLAT:
        source = crs
        auth = _authority(crs, 100)
        if auth is not None:
            try:
                source = _from_authority(*auth)
            except (_ProjCRSError, ProjError):
                pass
        if len(_TO_LONLAT) > 64:
            _TO_LONLAT.clear()
        _TO_LONLAT[crs.srs] = Transformer.from_crs(source, source.geodetic_crs, always_xy=True)
    return _TO_LONLAT[crs.srs]


@functools.lru_cache(maxsize=64)
def parse_text(text: str) -> CRS:
    """A CRS from its text, parsed once per process (a WKT takes PROJ about 0.1 s; every tile of
    a batch reads the same one). pyproj's CRS objects are immutable, so sharing one is safe."""
    _pyproj()
    return CRS.from_user_input(text)


@functools.lru_cache(maxsize=64)
def wkt_crs(text: str) -> CRS:
    """``CRS.from_wkt(text)``, parsed once per process (a file's CRS record, read by every tile)."""
    _pyproj()
    return CRS.from_wkt(text)


def _pyproj() -> None:
    """Bind this module's pyproj names (the import is paid once, by the first CRS)."""
    global CRS, Transformer, WktVersion, _ProjCRSError, ProjError
    if CRS is None:
        from pyproj import CRS, Transformer
        from pyproj.enums import WktVersion
        from pyproj.exceptions import CRSError as _ProjCRSError
        from pyproj.exceptions import ProjError


class _Area(NamedTuple):
    west: float
    south: float
    east: float
    north: float


#: Degrees the samples of a projected CRS's "inside" box keep inside its area of use plus
#: AREA_MARGIN_DEG (:func:`_inside_box`): room for what the grid of samples does not see.
_BOX_SLACK_DEG = 0.25


class KnownCRS:
    """A CRS parsed from a definition whose facts a run needs were found by pyproj before, in
    this process or an earlier one (:mod:`tinbuild.crs_cache`): its label, name, EPSG code, WKT,
    kind, unit and area of use. Those come from the facts; anything else (and every function of
    this module that needs more) builds pyproj's CRS from the text on first need (``.crs``), so
    a run that needs no more never imports pyproj. Only for CRSs that are not compound (their
    own horizontal CRS)."""

    __slots__ = ("srs", "facts", "_crs")

    def __init__(self, srs: str, facts: dict, crs=None):
        self.srs, self.facts, self._crs = srs, facts, crs

    @property
    def crs(self) -> CRS:
        """pyproj's CRS of the definition (parsed on first need)."""
        if self._crs is None:
            self._crs = parse_crs(self.srs)
        return self._crs

    @property
    def name(self) -> str:
        return self.facts["name"]

    @property
    def is_geographic(self) -> bool:
        return self.facts["geographic"]

    @property
    def is_projected(self) -> bool:
        return self.facts["projected"]

    @property
    def is_compound(self) -> bool:
        return False

    def to_wkt(self, *args, **kwargs) -> str:
        """pyproj's ``to_wkt``: its default answer from the facts."""
        return self.crs.to_wkt(*args, **kwargs) if args or kwargs else self.facts["wkt"]

    def to_epsg(self, min_confidence: int = 70):
        """pyproj's ``to_epsg``: its default answer from the facts."""
        if min_confidence != 70:
            return self.crs.to_epsg(min_confidence)
        return self.facts["epsg"]

    def inside(self, x: float, y: float) -> bool:
        """True when (x, y) is surely inside the area of use plus AREA_MARGIN_DEG (False: not
        sure; pyproj decides). Geographic: the test itself; projected: inside a box of its
        coordinates checked against the area when the facts were found (:func:`_inside_box`)."""
        if self.facts["geographic"]:
            return _lonlat_inside(x, y, _Area(*self.facts["area"]), AREA_MARGIN_DEG)
        box = self.facts["box"]
        return box is not None and box[0] <= x <= box[2] and box[1] <= y <= box[3]

    def __getattr__(self, attr):
        if attr.startswith("__") or attr in KnownCRS.__slots__:
            raise AttributeError(attr)
        return getattr(self.crs, attr)

    def __eq__(self, other):
        if other is None:
            return False
        if isinstance(other, KnownCRS):
            return self.srs == other.srs or self.crs == other.crs
        return self.crs == other

    def __hash__(self):
        return hash(self.facts["wkt"])  # pyproj: hash(crs.to_wkt())

    def __str__(self):
        return self.srs

    def __repr__(self):
        return repr(self.crs)

    def __reduce__(self):
        return (KnownCRS, (self.srs, self.facts))


def _real(crs):
    """pyproj's CRS of ``crs`` (a :class:`KnownCRS` builds it)."""
    return crs.crs if isinstance(crs, KnownCRS) else crs


def _inside_box(crs: CRS, area) -> list | None:
    """[x0, y0, x1, y1]: a box of a projected CRS's coordinates whose points all lie inside its
    area of use plus AREA_MARGIN_DEG, as :func:`area_of_use_warning` reckons (None when none is
    found). The box of the area's projected bounds, shrunk about its centre until a 33 x 33
    grid of its points lands inside the area plus AREA_MARGIN_DEG - _BOX_SLACK_DEG."""
    from pyproj.enums import TransformDirection

    if not crs.is_projected or area.west > area.east:
        return None
    try:
        to_lonlat = _to_lonlat(crs)
        bounds = to_lonlat.transform_bounds(area.west, area.south, area.east, area.north,
                                            direction=TransformDirection.INVERSE)  # fmt: skip
    except (_ProjCRSError, ProjError):
        return None
    if not all(np.isfinite(v) for v in bounds):
        return None
    cx, cy = 0.5 * (bounds[0] + bounds[2]), 0.5 * (bounds[1] + bounds[3])
    hw, hh = 0.5 * (bounds[2] - bounds[0]), 0.5 * (bounds[3] - bounds[1])
    m = AREA_MARGIN_DEG - _BOX_SLACK_DEG
    for _ in range(10):
        box = [cx - hw, cy - hh, cx + hw, cy + hh]
        gx, gy = np.meshgrid(np.linspace(box[0], box[2], 33), np.linspace(box[1], box[3], 33))
        try:
            lon, lat = to_lonlat.transform(gx.ravel(), gy.ravel(), errcheck=False)
        except (_ProjCRSError, ProjError):
            return None
        lon, lat = np.asarray(lon), np.asarray(lat)
        ok = np.isfinite(lon) & np.isfinite(lat) & (lat >= area.south - m) & (lon >= area.west - m)
        if (ok & (lat <= area.north + m) & (lon <= area.east + m)).all():
            return [float(v) for v in box]
        hw, hh = 0.7 * hw, 0.7 * hh
    return None


def crs_facts(crs: CRS) -> dict | None:
    """What a run asks of a CRS that is not compound, as JSON-ready values (None for a compound
    CRS): :class:`KnownCRS` answers from them."""
    _pyproj()
    if crs.is_compound:
        return None
    wkt = crs.to_wkt()
    if not wkt:
        return None
    area = _area_of_use(crs)
    if area is not None and not (crs.is_geographic or crs.geodetic_crs is not None):
        area = None
    unit, factor = horizontal_unit(crs)
    return {
        "label": crs_label(crs),
        "name": crs.name,
        "epsg": crs.to_epsg(),
        "wkt": wkt,
        "geographic": bool(crs.is_geographic),
        "projected": bool(crs.is_projected),
        "unit": [unit, factor],
        "area": None if area is None else [area.west, area.south, area.east, area.north],
        "box": None if area is None or crs.is_geographic else _inside_box(crs, area),
    }


_FACT_TYPES = {"label": str, "name": str, "epsg": (int, type(None)), "wkt": str,
               "geographic": bool, "projected": bool, "unit": list,
               "area": (list, type(None)), "box": (list, type(None))}  # fmt: skip


def _usable_facts(facts: dict) -> bool:
    """Whether facts read from the disk have every key :class:`KnownCRS` reads, of its type
    (an entry edited or damaged by hand is not used)."""
    if facts.keys() != _FACT_TYPES.keys():
        return False
    if not all(isinstance(facts[k], t) for k, t in _FACT_TYPES.items()):
        return False
    sizes = (("unit", 2), ("area", 4), ("box", 4))
    return all(facts[k] is None or len(facts[k]) == n for k, n in sizes)


def cached_crs(text: str, crs=None):
    """The :class:`KnownCRS` of the definition ``text`` from the disk cache
    (:mod:`tinbuild.crs_cache`), or None when it is not there. Given pyproj's ``crs`` of the
    text: one whose facts are found now and kept for the next run (``crs`` itself when it is
    compound)."""
    from tinbuild import crs_cache

    key = text.strip()
    if crs is None:
        facts = crs_cache.load(key) if key else None
        return KnownCRS(key, facts) if facts is not None and _usable_facts(facts) else None
    facts = crs_facts(crs)
    if facts is None:
        return crs
    crs_cache.store(key, facts)
    return KnownCRS(key, facts, crs)


def parse_known_crs(text: str, what: str = opt("crs")):
    """:func:`parse_crs` of a definition read from a file (a ``.prj`` sidecar), as a
    :class:`KnownCRS` whose facts the disk cache keeps (:func:`cached_crs`): a later run finds
    them there and needs pyproj only if it asks more of the CRS."""
    known = cached_crs(text)
    return known if known is not None else cached_crs(text, parse_crs(text, what))


def parse_crs(value, what: str = opt("crs")) -> CRS:
    """Parse anything :meth:`pyproj.CRS.from_user_input` accepts; raise CRSError quoting it."""
    if isinstance(value, KnownCRS):
        return value
    _pyproj()
    if isinstance(value, CRS):
        return value
    text = value.strip() if isinstance(value, str) else value
    if isinstance(text, str) and not text:
        raise CRSError(f"{what}: empty CRS string")
    try:
        if isinstance(text, str):
            return parse_text(text)
        return CRS.from_user_input(text)
    except (_ProjCRSError, ProjError, TypeError, ValueError) as exc:
        shown = text if not isinstance(text, str) or len(text) <= 80 else text[:77] + "..."
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise CRSError(f"{what}: cannot understand CRS {shown!r} ({reason})") from None


def crs_label(crs: CRS | None) -> str:
    """A short human name: 'EPSG:26995 (NAD83 / Mississippi West)' or the CRS name."""
    if crs is None:
        return "no CRS"
    if isinstance(crs, KnownCRS):
        return crs.facts["label"]
    auth = _authority(crs, 100)
    name = crs.name or "unnamed CRS"
    if auth is not None:
        return f"{auth[0]}:{auth[1]} ({name})"
    return name


def crs_equal(a: CRS | None, b: CRS | None) -> bool:
    """Whether two CRSs are the same system (axis order ignored; ESRI vs EPSG WKT tolerated)."""
    if a is None or b is None:
        return a is None and b is None
    if isinstance(a, KnownCRS) and isinstance(b, KnownCRS) and a.srs == b.srs:
        return True
    _pyproj()
    a, b = _real(a), _real(b)
    if a == b:
        return True
    try:
        if a.equals(b, ignore_axis_order=True):
            return True
    except (_ProjCRSError, ProjError):
        pass
    # The same EPSG system written by different software (ESRI .prj vs EPSG WKT2) does not compare
    # equal above; the authority code identified at high confidence settles it.
    code_a = _authority(a, 90)
    code_b = _authority(b, 90)
    return code_a is not None and code_a == code_b


def crs_to_esri_wkt(crs: CRS) -> str:
    """The CRS as ESRI WKT1, the dialect of shapefile ``.prj`` files."""
    _pyproj()
    crs = _real(crs)
    try:
        wkt = crs.to_wkt(WktVersion.WKT1_ESRI)
    except (_ProjCRSError, ProjError) as exc:
        raise CRSError(f"cannot write {crs_label(crs)} as ESRI WKT: {exc}") from None
    if not wkt:
        # Some CRSs (e.g. certain compound ones) have no ESRI WKT1 form; keep the horizontal part.
        horizontal = horizontal_crs(crs)
        if horizontal is not crs:
            return crs_to_esri_wkt(horizontal)
        raise CRSError(f"{crs_label(crs)} has no ESRI WKT1 representation for a .prj file")
    return wkt


def horizontal_crs(crs: CRS) -> CRS:
    """The horizontal component of a compound CRS (the CRS itself otherwise)."""
    if crs.is_compound:
        for sub in crs.sub_crs_list:
            if sub.is_projected or sub.is_geographic:
                return sub
    return crs


def horizontal_unit(crs: CRS) -> tuple[str, float]:
    """Name and factor to metres (or to radians for angles) of the first horizontal axis."""
    if isinstance(crs, KnownCRS):
        unit, factor = crs.facts["unit"]
        return unit, float(factor)
    axes = horizontal_crs(crs).axis_info
    if not axes:
        return "unknown", float("nan")
    return axes[0].unit_name, float(axes[0].unit_conversion_factor)


def _is_geographic(crs: CRS) -> bool:
    return bool(horizontal_crs(crs).is_geographic)


def looks_like_degrees(xy: np.ndarray, crs: CRS | None) -> bool:
    """True if the coordinates are (or look like) longitude/latitude degrees.

    With a CRS: whether it is geographic. Without: whether every |x| <= 180 and |y| <= 90.
    """
    if crs is not None:
        return _is_geographic(crs)
    xy = np.asarray(xy, dtype=np.float64)
    if xy.size == 0:
        return False
    return bool(np.all(np.abs(xy[:, 0]) <= 180.0) and np.all(np.abs(xy[:, 1]) <= 90.0))


def _area_of_use(crs: CRS):
    _pyproj()
    area = crs.area_of_use
    if area is None:
        auth = _authority(crs, 70)
        if auth is not None:
            try:
                area = _from_authority(*auth).area_of_use
            except (_ProjCRSError, ProjError):
                area = None
    return area


def _lonlat_inside(lon: float, lat: float, area, margin: float) -> bool:
    if not (np.isfinite(lon) and np.isfinite(lat)):
        return False
    if not (area.south - margin <= lat <= area.north + margin):
        return False
    if area.west <= area.east:
        return area.west - margin <= lon <= area.east + margin
    # The area crosses the antimeridian.
    return lon >= area.west - margin or lon <= area.east + margin


def _centre_lonlat(crs: CRS, x: float, y: float) -> tuple[float, float]:
    _pyproj()
    lon, lat = _to_lonlat(crs).transform(x, y, errcheck=False)
    return float(lon), float(lat)


def area_of_use_warning(xy: np.ndarray, crs: CRS, source: str) -> str | None:
    """A warning if the centre of the data lies outside the area of use of ``crs``.

    That is the symptom of a header naming the wrong CRS or the wrong unit (a tile in US survey
    feet declared in metres lands hundreds of kilometres away). When reading the coordinates in
    another length unit would put them inside, the warning says so. None when all is well or when
    the CRS has no area of use to check against.
    """
    xy = np.asarray(xy, dtype=np.float64)
    if xy.size == 0:
        return None
    if isinstance(crs, KnownCRS):
        if crs.facts["area"] is None:
            return None
        if crs.inside(0.5 * (float(np.min(xy[:, 0])) + float(np.max(xy[:, 0]))),
                      0.5 * (float(np.min(xy[:, 1])) + float(np.max(xy[:, 1])))):  # fmt: skip
            return None
        crs = crs.crs  # outside, or not sure: pyproj decides and words the warning
    _pyproj()
    horizontal = horizontal_crs(crs)
    area = _area_of_use(crs) or _area_of_use(horizontal)
    if area is None or not (horizontal.is_geographic or horizontal.geodetic_crs is not None):
        return None
    cx = 0.5 * (float(np.min(xy[:, 0])) + float(np.max(xy[:, 0])))
    cy = 0.5 * (float(np.min(xy[:, 1])) + float(np.max(xy[:, 1])))
    try:
        if horizontal.is_geographic:
            lon, lat = cx, cy
        else:
            lon, lat = _centre_lonlat(horizontal, cx, cy)
    except (_ProjCRSError, ProjError):
        return None
    if _lonlat_inside(lon, lat, area, AREA_MARGIN_DEG):
        return None
    hint = ""
    if horizontal.is_projected:
        unit, factor = horizontal_unit(horizontal)
        # Try the two classic mix-ups: feet written where the CRS says metres, and the reverse.
        alternatives = []
        if abs(factor - 1.0) < 1e-12:
            alternatives = [("US survey feet", _US_FOOT), ("international feet", _FOOT)]
        elif abs(factor - _US_FOOT) < 1e-9 or abs(factor - _FOOT) < 1e-9:
            alternatives = [("metres", 1.0 / factor)]
        for name, scale in alternatives:
            # Reinterpret the numbers in another unit, keeping false easting/northing in the CRS's
            # own unit: convert the coordinate to the CRS unit and transform that.
            try:
                alon, alat = _centre_lonlat(horizontal, cx * scale, cy * scale)
            except (_ProjCRSError, ProjError):
                continue
            if _lonlat_inside(alon, alat, area, AREA_MARGIN_DEG):
                hint = (
                    f"; read as {name} they would fall inside ({alon:.2f}, {alat:.2f}), so the "
                    f"header probably names the wrong unit"
                )
                break
    where = f"({lon:.2f}, {lat:.2f})" if np.isfinite(lon) and np.isfinite(lat) else "(off the map)"
    return (
        f"{source}: the data centre {where} lies outside the area of use of {crs_label(crs)} "
        f"(lon {area.west:.2f}..{area.east:.2f}, lat {area.south:.2f}..{area.north:.2f}): the "
        f"file may name the wrong CRS or units{hint}; check it and pass --crs to override"
    )


def _beyond_area_of_use(out: np.ndarray, dst: CRS) -> np.ndarray:
    """(N,) bool: projected points farther outside ``dst``'s area of use than its own size.

    A projection's singular places (the poles of Mercator) map to huge but finite coordinates;
    the area of use, projected and widened by its own width and height on each side, bounds
    where a point can sensibly land (a UTM point a zone or two away stays inside).
    """
    _pyproj()
    horizontal = horizontal_crs(dst)
    area = horizontal.area_of_use
    if area is None or not horizontal.is_projected:
        return np.zeros(len(out), dtype=bool)
    try:
        to_dst = Transformer.from_crs(horizontal.geodetic_crs, horizontal, always_xy=True)
        left, bottom, right, top = to_dst.transform_bounds(
            area.west, area.south, area.east, area.north, errcheck=True
        )
    except (_ProjCRSError, ProjError):
        return np.zeros(len(out), dtype=bool)
    if not all(np.isfinite(v) for v in (left, bottom, right, top)):
        return np.zeros(len(out), dtype=bool)
    w, h = right - left, top - bottom
    return (
        (out[:, 0] < left - w) | (out[:, 0] > right + w) | (out[:, 1] < bottom - h)
        | (out[:, 1] > top + h)
    )  # fmt: skip


def reproject_xy(xy: np.ndarray, src: CRS, dst: CRS) -> np.ndarray:
    """Reproject the (N, 2) x, y columns from ``src`` to ``dst`` (always_xy, x = easting/lon).

    Raises CRSError if pyproj cannot build the transformation or a point does not convert.
    """
    _pyproj()
    src, dst = _real(src), _real(dst)
    xy = np.asarray(xy, dtype=np.float64)
    try:
        transformer = Transformer.from_crs(horizontal_crs(src), horizontal_crs(dst), always_xy=True)
        x, y = transformer.transform(xy[:, 0], xy[:, 1], errcheck=False)
    except (_ProjCRSError, ProjError) as exc:
        raise CRSError(
            f"cannot reproject from {crs_label(src)} to {crs_label(dst)}: {exc}"
        ) from None
    out = np.column_stack([np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)])
    bad = ~np.isfinite(out).all(axis=1)
    far = _beyond_area_of_use(out, dst) & ~bad
    if far.any():
        first = int(np.flatnonzero(far)[0])
        raise CRSError(
            f"{int(far.sum())} point(s) do not reproject from {crs_label(src)} to "
            f"{crs_label(dst)}: they land far outside its area of use (first: x="
            f"{float(xy[first, 0])!r}, y={float(xy[first, 1])!r} -> {float(out[first, 0]):.6g}, "
            f"{float(out[first, 1]):.6g}), where the projection does not hold (a pole in "
            "Mercator, say)"
        )
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise CRSError(
            f"{int(bad.sum())} point(s) cannot be reprojected from {crs_label(src)} to "
            f"{crs_label(dst)} (first: x={float(xy[first, 0])!r}, y={float(xy[first, 1])!r}); "
            f"are they really in {crs_label(src)}?"
        )
    return out
