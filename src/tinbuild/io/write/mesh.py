"""Mesh exports of a TIN: PLY (binary), Wavefront OBJ and SMS 2DM.

:func:`write_mesh` writes the triangles that the boundary-control mask ``keep`` keeps, and only
the points they use, renumbered densely in the Tin's point order. Faces keep the Tin's
orientation: counter-clockwise seen from above (+z), so the face normals point up.

``.ply``
    ``format binary_little_endian 1.0``; ``element vertex N`` with ``property double x / y / z``
    and ``element face M`` with ``property list uchar int vertex_indices`` (0-based), written
    from numpy structured arrays. The CRS, when there is one, goes in ``comment`` lines:
    ``comment crs EPSG:25832`` (when pyproj finds the code) and ``comment crs_wkt`` + one-line
    WKT1 (GDAL's dialect). The format has no standard CRS field; readers ignore comments.
``.obj``
    ``v x y z`` lines and ``f i j k`` lines (1-based), comments (``#``) with the CRS.
``.2dm``
    SMS 2DM as QGIS (MDAL) reads it: ``MESH2D`` on the first line (MDAL refuses the file
    otherwise), ``MESHNAME``, ``NUM_MATERIALS_PER_ELEM 1``, then ``E3T id n1 n2 n3 1`` (material
    1) and ``ND id x y z`` lines, 1-based, fields separated by single spaces (MDAL splits on
    spaces). The format cannot hold a CRS; like SMS, tinbuild writes it to a ``.prj`` sidecar
    (ESRI WKT, as in a shapefile) next to the mesh. QGIS does not read that file: set the
    layer's CRS by hand (Layer Properties > Source) -- the ``.prj`` says which.

Coordinates are written so that they read back bit for bit: the text formats use the shortest
exact decimal (the digits of Python's ``repr``, :mod:`tinbuild.io.write.numtext`), PLY the doubles
themselves. Text is formatted and written in blocks of rows, never as one string. Every output
is atomic (:mod:`tinbuild.io.write.atomic`): an existing file is refused without ``overwrite``, and
a failed or interrupted write leaves nothing behind.

A Tin without z cannot be written (:class:`OutputError`): a mesh of a terrain needs its
elevations, and inventing 0 would pass for data.
"""

from __future__ import annotations

import os
import time

import numpy as np

from tinbuild import __version__
from tinbuild.errors import InputError, OutputError, opt
from tinbuild.formats import OUTPUT_EXTENSIONS

__all__ = ["FORMATS", "mesh_format", "select_mesh", "write_mesh"]

FORMATS = {ext: name for ext, (kind, name) in OUTPUT_EXTENSIONS.items() if kind == "mesh"}
"""Output extension (lower case) -> mesh format name (the ``-f`` driver name)."""

#: Rows formatted per block of a text output (about 5 MB of text at a time).
BLOCK_ROWS = 65536


def mesh_format(path, fmt: str | None = None) -> str:
    """``"PLY"``, ``"OBJ"`` or ``"2DM"`` for ``path`` (``fmt`` wins over the extension)."""
    from tinbuild.formats import library_driver

    return library_driver(path, fmt, "mesh", "mesh format")


def select_mesh(tin, keep=None, what: str = "a mesh") -> tuple[np.ndarray, np.ndarray]:
    """``(points, faces)`` of the kept triangles: the (n, 3) float64 points they use, in the
    Tin's order, and the (m, 3) int64 0-based CCW faces into them.

    Raises :class:`InputError` for a malformed ``keep``, :class:`OutputError` when nothing is
    kept or the Tin has no z (``what`` names the output in the message).
    """
    triangles = np.asarray(tin.triangles)
    n_tri = len(triangles)
    if keep is not None:
        keep = np.asarray(keep)
        if keep.dtype != np.bool_ or keep.shape != (n_tri,):
            raise InputError(
                f"keep must be a boolean mask of shape ({n_tri},), got {keep.dtype} {keep.shape}"
            )
        triangles = triangles[keep]
    if len(triangles) == 0:
        raise OutputError(f"no triangle to write to {what} (every triangle was trimmed)")
    has_z = getattr(tin, "has_z", None)
    points = np.asarray(tin.points, dtype=np.float64)
    if has_z is None:
        has_z = not np.isnan(points[:, 2]).all()
    if not has_z:
        raise OutputError(
            f"{what} needs elevations, and the points have no z (name the z column with {opt('z')})"
        )
    used = np.zeros(len(points), dtype=bool)
    used[triangles.ravel()] = True
    new_id = np.cumsum(used, dtype=np.int64) - 1
    faces = new_id[triangles]
    points = points[used]
    bad = ~np.isfinite(points).all(axis=1)
    if bad.any():
        first = points[np.flatnonzero(bad)[0]]
        raise OutputError(
            f"{what}: {int(bad.sum())} point(s) with a non-finite coordinate, "
            f"e.g. {first[0]!r} {first[1]!r} {first[2]!r}"
        )
    return points, faces


def _crs_lines(crs_obj) -> list[str]:
    """``["crs EPSG:25832", "crs_wkt PROJCRS[...]"]`` (ASCII, one line each), [] without CRS."""
    if crs_obj is None:
        return []
    lines = []
    auth = crs_obj.to_authority(min_confidence=90)
    if auth is not None:
        lines.append(f"crs {auth[0]}:{auth[1]}")
    from pyproj.enums import WktVersion

    try:
        wkt = crs_obj.to_wkt(WktVersion.WKT1_GDAL) or crs_obj.to_wkt()
    except Exception:  # a CRS that WKT1 cannot express
        wkt = crs_obj.to_wkt()
    wkt = " ".join(wkt.split())
    lines.append("crs_wkt " + wkt)
    return [line.encode("ascii", "replace").decode("ascii") for line in lines]


def _write_blocks(f, fmt, total_rows, make_block, progress, done, total):
    """Format and write ``total_rows`` rows in blocks; ``make_block(a, b)`` gives the rows'
    (ints, floats) arrays. Returns the updated ``done`` count of the progress."""
    from tinbuild.io.write.numtext import format_rows

    for a in range(0, total_rows, BLOCK_ROWS):
        b = min(a + BLOCK_ROWS, total_rows)
        ints, floats = make_block(a, b)
        f.write(format_rows(fmt, ints, floats))
        done += b - a
        if progress is not None:
            progress(done, total)
    return done


def _write_ply(f, points, faces, crs_obj, progress):
    header = [
        "ply",
        "format binary_little_endian 1.0",
        f"comment written by tinbuild {__version__}",
    ]
    header += ["comment " + line for line in _crs_lines(crs_obj)]
    header += [
        f"element vertex {len(points)}",
        "property double x",
        "property double y",
        "property double z",
        f"element face {len(faces)}",
        "property list uchar int vertex_indices",
        "end_header",
    ]
    f.write(("\n".join(header) + "\n").encode("ascii"))
    total = len(points) + len(faces)
    block = 1 << 20
    done = 0
    vertex = np.dtype([("x", "<f8"), ("y", "<f8"), ("z", "<f8")])
    for a in range(0, len(points), block):
        chunk = points[a : a + block]
        rec = np.empty(len(chunk), dtype=vertex)
        rec["x"], rec["y"], rec["z"] = chunk[:, 0], chunk[:, 1], chunk[:, 2]
        f.write(rec.tobytes())
        done += len(chunk)
        if progress is not None:
            progress(done, total)
    face = np.dtype([("n", "u1"), ("v", "<i4", (3,))])  # packed: 13 bytes a face
    for a in range(0, len(faces), block):
        chunk = faces[a : a + block]
        rec = np.empty(len(chunk), dtype=face)
        rec["n"] = 3
        rec["v"] = chunk
        f.write(rec.tobytes())
        done += len(chunk)
        if progress is not None:
            progress(done, total)


def _write_obj(f, points, faces, crs_obj, name, progress):
    from tinbuild.io.write.numtext import RowFormat

    head = [f"# written by tinbuild {__version__}: a TIN, faces counter-clockwise seen from +z"]
    head += ["# " + line for line in _crs_lines(crs_obj)]
    head += [f"# {len(points)} vertices, {len(faces)} faces", f"o {_one_word(name)}"]
    f.write(("\n".join(head) + "\n").encode("ascii", "replace"))
    total = len(points) + len(faces)
    done = _write_blocks(
        f,
        RowFormat(["v ", "f", " ", "f", " ", "f", "\n"]),
        len(points),
        lambda a, b: (None, points[a:b]),
        progress,
        0,
        total,
    )
    _write_blocks(
        f,
        RowFormat(["f ", "i", " ", "i", " ", "i", "\n"]),
        len(faces),
        lambda a, b: (faces[a:b] + 1, None),
        progress,
        done,
        total,
    )


def _write_2dm(f, points, faces, name, progress):
    from tinbuild.io.write.numtext import RowFormat

    safe = name.replace('"', "'")
    head = ["MESH2D", f'MESHNAME "{safe}"', "NUM_MATERIALS_PER_ELEM 1"]
    f.write(("\n".join(head) + "\n").encode("ascii", "replace"))
    total = len(points) + len(faces)

    def element_rows(a, b):
        ints = np.empty((b - a, 4), dtype=np.int64)
        ints[:, 0] = np.arange(a + 1, b + 1)
        ints[:, 1:] = faces[a:b] + 1
        return ints, None

    done = _write_blocks(
        f,
        RowFormat(["E3T ", "i", " ", "i", " ", "i", " ", "i", " 1\n"]),
        len(faces),
        element_rows,
        progress,
        0,
        total,
    )
    _write_blocks(
        f,
        RowFormat(["ND ", "i", " ", "f", " ", "f", " ", "f", "\n"]),
        len(points),
        lambda a, b: (np.arange(a + 1, b + 1)[:, None], points[a:b]),
        progress,
        done,
        total,
    )


def _one_word(name: str) -> str:
    return "_".join(name.split()) or "tin"


def write_mesh(
    path, tin, keep=None, crs=None, overwrite=False, progress=None, fmt=None, name=None
) -> dict:
    """Write the (trimmed) TIN as a PLY, OBJ or 2DM mesh.

    Parameters
    ----------
    path
        Output file; the format comes from its extension (``.ply .obj .2dm``) unless ``fmt``
        names it (``"PLY"``, ``"OBJ"``, ``"2DM"``, case-insensitive).
    tin : Tin
        Must have z (:class:`OutputError` otherwise).
    keep : (T,) bool array, optional
        The triangles to write; all when None. Points used by no kept triangle are left out.
    crs
        Anything :func:`tinbuild.crs.parse_crs` accepts, or None. PLY and OBJ carry it in
        comments; 2DM in a ``.prj`` sidecar.
    overwrite
        Replace an existing output (and its ``.prj``); otherwise :class:`OutputError`.
    progress
        Optional ``progress(done, total)`` callback, called after each block of rows.
    name
        Mesh name (OBJ ``o``, 2DM ``MESHNAME``); default: the file's stem.

    Returns
    -------
    dict
        ``driver``, ``points``, ``faces``, ``bytes`` and ``seconds`` (``select``, ``write``,
        ``total``).

    Examples
    --------
    >>> import tinbuild
    >>> tin = tinbuild.triangulate([[0, 0, 1], [1, 0, 2], [0, 1, 3], [1, 1, 4]])
    >>> write_mesh("tin.ply", tin)["faces"]  # doctest: +SKIP
    2
    """
    from tinbuild.io.write.atomic import atomic_output

    t_start = time.perf_counter()
    driver = mesh_format(path, fmt)
    crs_obj = None
    if crs is not None:
        from tinbuild.crs import parse_crs

        crs_obj = parse_crs(crs)
    if name is None:
        name = os.path.splitext(os.path.basename(os.fspath(path)))[0]
    points, faces = select_mesh(tin, keep, what=f"a {driver} mesh")
    prj = None
    sidecars = ()
    if driver == "2DM":
        sidecars = (".prj",)
        if crs_obj is not None:
            from tinbuild.crs import crs_to_esri_wkt

            prj = crs_to_esri_wkt(crs_obj)
    t_select = time.perf_counter() - t_start
    t0 = time.perf_counter()
    with atomic_output(path, overwrite=overwrite, sidecars=sidecars) as target:
        with open(target.tmp, "wb") as f:
            if driver == "PLY":
                _write_ply(f, points, faces, crs_obj, progress)
            elif driver == "OBJ":
                _write_obj(f, points, faces, crs_obj, name, progress)
            else:
                _write_2dm(f, points, faces, name, progress)
        if prj is not None:
            with open(target.sidecar(".prj"), "w", encoding="ascii", errors="replace") as f:
                f.write(prj)
        size = os.path.getsize(target.tmp)
    t_write = time.perf_counter() - t0
    return {
        "driver": driver,
        "points": int(len(points)),
        "faces": int(len(faces)),
        "bytes": int(size),
        "seconds": {"select": t_select, "write": t_write, "total": time.perf_counter() - t_start},
    }
