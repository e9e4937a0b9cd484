"""LandXML 1.2 export of a TIN surface.

:func:`write_landxml` writes one ``Surface`` with a ``Definition surfType="TIN"``: the points
that the kept triangles use as ``<P id="k">northing easting elevation</P>`` (1-based ids, dense,
in the Tin's point order; **y x z**, the order of the format) and the kept triangles as
``<F>i j k</F>`` (ids of the ``P`` elements, counter-clockwise seen from above, as the Tin has
them). Around them:

* ``LandXML`` with the 1.2 namespace, ``version="1.2"``, ``date`` and ``time`` (local time of
  writing);
* ``Units``: ``Metric`` with ``linearUnit="meter"``, or ``Imperial`` with
  ``linearUnit="USSurveyFoot"`` or ``"foot"``, from the linear unit of the CRS (pyproj); the
  other attributes that the schema requires are the matching area / volume / temperature /
  pressure units. Without a CRS the surface is written as metres, with a warning. A
  geographic CRS is refused (:class:`CRSError`): LandXML surfaces are in a projected grid, and
  software reading the file would take degrees for metres -- reproject with ``--to-crs``.
  Units other than the metre, the US survey foot and the international foot are refused too.
* ``CoordinateSystem`` with ``name``, ``epsgCode`` when pyproj identifies one (for a compound
  CRS, the compound code, else the horizontal one) and ``ogcWktCode`` (the OGC WKT1, so that a
  CRS without an EPSG code is still described);
* ``Application name="tinbuild"`` with the version;
* with breaklines, ``Surface/SourceData/Breaklines``: one ``Breakline`` (``brkType="standard"``,
  ``desc`` "hard" or "soft") per chain of constrained edges of the kept triangles, its
  ``PntList3D`` in the same northing easting elevation order, so that software that rebuilds
  the surface from its source data (Civil 3D does) keeps the lines too. The faces already
  follow them.

The text is formatted in blocks of rows by the numba kernels of :mod:`tinbuild.io.write.numtext` and
written as it is made, never held whole in memory. Coordinates are the shortest decimals that
read back as the same doubles (the digits of Python's ``repr``), so a reader gets the Tin's
coordinates bit for bit. A Tin without z is refused (:class:`OutputError`): a TIN surface needs
elevations. The output is atomic (:mod:`tinbuild.io.write.atomic`).
"""

from __future__ import annotations

import datetime as _dt
import os
import time
import warnings
from xml.sax.saxutils import quoteattr

import numpy as np

from tinbuild import __version__
from tinbuild.errors import CRSError, opt

__all__ = ["NAMESPACE", "landxml_units", "write_landxml"]

NAMESPACE = "http://www.landxml.org/schema/LandXML-1.2"
SCHEMA_LOCATION = f"{NAMESPACE} {NAMESPACE}/LandXML-1.2.xsd"

_US_FOOT = 1200.0 / 3937.0
_FOOT = 0.3048

#: The attributes of ``Metric`` / ``Imperial`` (the schema requires area, linear, volume,
#: temperature and pressure units).
_UNIT_ATTRIBUTES = {
    "Metric": {
        "areaUnit": "squareMeter",
        "linearUnit": "meter",
        "volumeUnit": "cubicMeter",
        "temperatureUnit": "celsius",
        "pressureUnit": "milliBars",
        "angularUnit": "decimal degrees",
        "directionUnit": "decimal degrees",
    },
    "Imperial": {
        "areaUnit": "squareFoot",
        "linearUnit": "foot",
        "volumeUnit": "cubicFeet",
        "temperatureUnit": "fahrenheit",
        "pressureUnit": "inHG",
        "angularUnit": "decimal degrees",
        "directionUnit": "decimal degrees",
    },
}


def landxml_units(crs_obj) -> tuple[str, str, str | None]:
    """``(system, linearUnit, warning)`` for a pyproj CRS (or None): ``("Metric", "meter",
    None)``, ``("Imperial", "USSurveyFoot", None)``, ... Raises :class:`CRSError` for a
    geographic CRS or a unit LandXML cannot name."""
    from tinbuild.crs import crs_label, horizontal_crs, horizontal_unit

    if crs_obj is None:
        return "Metric", "meter", "no CRS: the LandXML surface is written in metres (Units)"
    horizontal = horizontal_crs(crs_obj)
    if horizontal.is_geographic:
        raise CRSError(
            f"LandXML needs projected coordinates (northing, easting), not the degrees of "
            f"{crs_label(crs_obj)}; reproject with {opt('to_crs')}"
        )
    unit, factor = horizontal_unit(crs_obj)
    if factor == 1.0:
        return "Metric", "meter", None
    if abs(factor - _US_FOOT) < 1e-12:
        return "Imperial", "USSurveyFoot", None
    if abs(factor - _FOOT) < 1e-12:
        return "Imperial", "foot", None
    raise CRSError(
        f"LandXML cannot name the unit {unit!r} of {crs_label(crs_obj)} (only metre, US survey "
        f"foot and foot); reproject with {opt('to_crs')}"
    )


def _epsg(crs_obj) -> int | None:
    """The EPSG code of the CRS, else of its horizontal part (a compound CRS), else None."""
    from tinbuild.crs import horizontal_crs

    if crs_obj is None:
        return None
    code = crs_obj.to_epsg()
    if code is None:
        code = horizontal_crs(crs_obj).to_epsg()
    return code


def _attrs(pairs) -> str:
    return "".join(f" {k}={quoteattr(str(v))}" for k, v in pairs if v is not None)


def _header(crs_obj, system, linear, name, elev_min, elev_max, now, breaklines=()) -> str:
    units = dict(_UNIT_ATTRIBUTES[system])
    units["linearUnit"] = linear
    lines = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        "<LandXML"
        + _attrs(
            [
                ("xmlns", NAMESPACE),
                ("xmlns:xsi", "http://www.w3.org/2001/XMLSchema-instance"),
                ("xsi:schemaLocation", SCHEMA_LOCATION),
                ("version", "1.2"),
                ("date", now.strftime("%Y-%m-%d")),
                ("time", now.strftime("%H:%M:%S")),
                ("readOnly", "false"),
            ]
        )
        + ">",
        "  <Units>",
        f"    <{system}{_attrs(units.items())}/>",
        "  </Units>",
    ]
    if crs_obj is not None:
        from pyproj.enums import WktVersion

        epsg = _epsg(crs_obj)
        try:
            wkt = crs_obj.to_wkt(WktVersion.WKT1_GDAL) or crs_obj.to_wkt()
        except Exception:  # a CRS that WKT1 cannot express
            wkt = crs_obj.to_wkt()
        lines.append(
            "  <CoordinateSystem"
            + _attrs([("name", crs_obj.name), ("epsgCode", epsg), ("ogcWktCode", wkt)])
            + "/>"
        )
    lines += [
        "  <Application"
        + _attrs(
            [
                ("name", "tinbuild"),
                ("desc", "exact Delaunay TIN from elevation points"),
                ("manufacturer", "tinbuild"),
                ("version", __version__),
                ("timeStamp", now.strftime("%Y-%m-%dT%H:%M:%S")),
            ]
        )
        + "/>",
        "  <Surfaces>",
        f"    <Surface{_attrs([('name', name)])}>",
        *breaklines,
        "      <Definition"
        + _attrs([("surfType", "TIN"), ("elevMin", repr(elev_min)), ("elevMax", repr(elev_max))])
        + ">",
        "        <Pnts>",
    ]
    return "\n".join(lines) + "\n"


def breakline_chains(tin, keep=None) -> list:
    """The constrained edges of the kept triangles joined into chains: a list of
    (vertex ids (k,), kind 1 hard / 2 soft). A chain runs through vertices with exactly two
    constrained edges of its kind, so it stops at line ends, junctions and crossings."""
    cons = getattr(tin, "edge_constraint", None)
    if cons is None or not np.any(cons):
        return []
    ed = np.asarray(tin.edge_table)
    rows = np.flatnonzero(cons)
    if keep is not None:
        keep = np.asarray(keep, bool)
        left, right = ed[rows, 2], ed[rows, 3]
        kept = ((left >= 0) & keep[np.maximum(left, 0)]) | (
            (right >= 0) & keep[np.maximum(right, 0)]
        )
        rows = rows[kept]
    chains = []
    for kind in (1, 2):
        sel = rows[np.asarray(cons)[rows] == kind]
        if sel.size == 0:
            continue
        adj = {}
        for a, b in ed[sel, :2].tolist():
            adj.setdefault(a, []).append(b)
            adj.setdefault(b, []).append(a)
        used = set()

        for v, nbs in adj.items():  # from the ends and junctions first
            if len(nbs) != 2:
                for w in nbs:
                    if (min(v, w), max(v, w)) not in used:
                        chains.append((np.array(_walk_chain(adj, used, v, w)), kind))
        for v, nbs in adj.items():  # what is left are closed loops
            for w in nbs:
                if (min(v, w), max(v, w)) not in used:
                    chains.append((np.array(_walk_chain(adj, used, v, w)), kind))
    return chains


def _walk_chain(adj, used, start, nxt) -> list:
    """Follow constrained edges from start through nxt while the vertices have two of them."""
    line = [start, nxt]
    used.add((min(start, nxt), max(start, nxt)))
    prev, cur = start, nxt
    while len(adj[cur]) == 2:
        step = adj[cur][0] if adj[cur][0] != prev else adj[cur][1]
        key = (min(cur, step), max(cur, step))
        if key in used:
            break
        used.add(key)
        line.append(step)
        prev, cur = cur, step
    return line


def _breaklines_xml(tin, chains) -> list:
    if not chains:
        return []
    pts = np.asarray(tin.points, dtype=np.float64)
    out = ["      <SourceData>", "        <Breaklines>"]
    for i, (ids, kind) in enumerate(chains):
        xyz = pts[ids]
        text = " ".join(f"{float(y)!r} {float(x)!r} {float(z)!r}" for x, y, z in xyz)
        desc = "hard" if kind == 1 else "soft"
        out.append(
            f'          <Breakline name="{i + 1}" desc="{desc}" brkType="standard">'
            f"<PntList3D>{text}</PntList3D></Breakline>"
        )
    out += ["        </Breaklines>", "      </SourceData>"]
    return out


def write_landxml(
    path, tin, keep=None, crs=None, overwrite=False, progress=None, name=None
) -> dict:
    """Write the (trimmed) TIN as a LandXML 1.2 surface.

    Parameters
    ----------
    path
        Output file (``.xml`` or ``.landxml``).
    tin : Tin
        Must have z (:class:`OutputError` otherwise).
    keep : (T,) bool array, optional
        The triangles to write; all when None. Points used by no kept triangle are left out
        and the others renumbered 1..n.
    crs
        Anything :func:`tinbuild.crs.parse_crs` accepts, or None (written as metres, with a
        warning). Gives ``Units`` and ``CoordinateSystem``.
    overwrite
        Replace an existing output; otherwise :class:`OutputError`.
    progress
        Optional ``progress(done, total)`` callback, called after each block of rows.
    name
        The ``Surface`` name; default: the file's stem.

    Returns
    -------
    dict
        ``driver`` ("LandXML"), ``points``, ``faces``, ``units`` (the ``linearUnit``),
        ``epsg``, ``bytes`` and ``seconds`` (``select``, ``write``, ``total``).
    """
    from tinbuild.io.write.atomic import atomic_output
    from tinbuild.io.write.mesh import BLOCK_ROWS, select_mesh
    from tinbuild.io.write.numtext import RowFormat, format_rows

    t_start = time.perf_counter()
    crs_obj = None
    if crs is not None:
        from tinbuild.crs import parse_crs

        crs_obj = parse_crs(crs)
    system, linear, warning = landxml_units(crs_obj)
    if name is None:
        name = os.path.splitext(os.path.basename(os.fspath(path)))[0]
    points, faces = select_mesh(tin, keep, what="a LandXML surface")
    if warning is not None:
        warnings.warn(warning, stacklevel=2)
    now = _dt.datetime.now()
    elev_min = float(points[:, 2].min())
    elev_max = float(points[:, 2].max())
    chains = breakline_chains(tin, keep)
    header = _header(
        crs_obj, system, linear, name, elev_min, elev_max, now, _breaklines_xml(tin, chains)
    )
    t_select = time.perf_counter() - t_start

    t0 = time.perf_counter()
    n_pts, n_faces = len(points), len(faces)
    total = n_pts + n_faces
    point_row = RowFormat(['          <P id="', "i", '">', "f", " ", "f", " ", "f", "</P>\n"])
    face_row = RowFormat(["          <F>", "i", " ", "i", " ", "i", "</F>\n"])
    done = 0
    with atomic_output(path, overwrite=overwrite) as target:
        with open(target.tmp, "wb") as f:
            f.write(header.encode("utf-8"))
            for a in range(0, n_pts, BLOCK_ROWS):
                b = min(a + BLOCK_ROWS, n_pts)
                ids = np.arange(a + 1, b + 1, dtype=np.int64)[:, None]
                f.write(format_rows(point_row, ids, points[a:b][:, [1, 0, 2]]))
                done += b - a
                if progress is not None:
                    progress(done, total)
            f.write(b"        </Pnts>\n        <Faces>\n")
            for a in range(0, n_faces, BLOCK_ROWS):
                b = min(a + BLOCK_ROWS, n_faces)
                f.write(format_rows(face_row, faces[a:b] + 1))
                done += b - a
                if progress is not None:
                    progress(done, total)
            f.write(
                b"        </Faces>\n      </Definition>\n    </Surface>\n"
                b"  </Surfaces>\n</LandXML>\n"
            )
        size = os.path.getsize(target.tmp)
    t_write = time.perf_counter() - t0
    return {
        "driver": "LandXML",
        "points": int(n_pts),
        "faces": int(n_faces),
        "breaklines": len(chains),
        "units": linear,
        "epsg": _epsg(crs_obj),
        "bytes": int(size),
        "seconds": {"select": t_select, "write": t_write, "total": time.perf_counter() - t_start},
    }
