"""The TIN as a CAD drawing (``-o tin.dxf``): a DXF R12 file written with ezdxf's stream
writer (``ezdxf.addons.r12writer``), which AutoCAD, Civil 3D, BricsCAD, QGIS and GDAL's DXF
driver open.

* One ``3DFACE`` per kept triangle, on layer ``TIN``: its three corners counter-clockwise seen
  from above, the fourth corner equal to the third (the DXF reference's triangle). Civil 3D
  builds a surface from them (Surface > Definition > Drawing Objects > 3D Faces).
* With contours (``--contours``): one 3D ``POLYLINE`` per contour line, on layer ``CONTOURS``,
  every vertex at the line's level; a closed contour is a closed polyline (its repeated end
  vertex left out).

The file is streamed (no drawing is held in memory) and atomic (:mod:`tinbuild.io.write.atomic`):
an existing file is refused without ``overwrite``, a failed or interrupted write leaves
nothing. The writer rounds coordinates to 6 decimals (a micrometre in metres or feet); since
that would be 0.1 m in degrees, and a drawing is in the plane anyway, a geographic CRS is
refused (reproject with ``--to-crs``). DXF has no coordinate reference system: the CRS is not
in the file (set the drawing's coordinate system in the CAD program).
"""

from __future__ import annotations

import os
import time

from tinbuild.errors import CRSError, opt

__all__ = ["CONTOUR_LAYER", "TIN_LAYER", "write_dxf"]

TIN_LAYER = "TIN"
CONTOUR_LAYER = "CONTOURS"

#: Faces written between two progress reports.
BLOCK = 8192


def check_crs(crs_obj) -> None:
    """A drawing is in the plane: a geographic CRS is a :class:`CRSError`."""
    if crs_obj is None:
        return
    from tinbuild.crs import crs_label, horizontal_crs

    if horizontal_crs(crs_obj).is_geographic:
        raise CRSError(f"a DXF drawing needs projected coordinates, not the degrees of "
                       f"{crs_label(crs_obj)}; reproject with {opt('to_crs')}")  # fmt: skip


def write_dxf(path, tin, keep=None, crs=None, overwrite=False, progress=None,
              contours=None) -> dict:  # fmt: skip
    """Write the (trimmed) TIN as DXF 3DFACEs (and ``contours``, a
    :class:`tinbuild.contours.Contours`, as 3D polylines).

    Returns ``driver``, ``faces``, ``contours`` (polylines written), ``bytes`` and ``seconds``.
    Raises :class:`~tinbuild.errors.OutputError` (an existing file without ``overwrite``, no
    triangle kept, a TIN without z, a full disk) or :class:`~tinbuild.errors.CRSError`
    (degrees).
    """
    from ezdxf.addons.r12writer import r12writer

    from tinbuild.io.write.atomic import atomic_output
    from tinbuild.io.write.mesh import select_mesh

    t_start = time.perf_counter()
    crs_obj = None
    if crs is not None:
        from tinbuild.crs import parse_crs

        crs_obj = parse_crs(crs)
    check_crs(crs_obj)
    points, faces = select_mesh(tin, keep, what="a DXF drawing")
    n_lines = 0 if contours is None else len(contours)
    total = len(faces) + n_lines
    with atomic_output(path, overwrite=overwrite) as target:
        with open(target.tmp, "w", encoding="ascii", newline="\n") as f, r12writer(f) as dxf:
            done = 0
            for a in range(0, len(faces), BLOCK):
                corners = points[faces[a : a + BLOCK]].tolist()
                for c in corners:
                    dxf.add_3dface(c, layer=TIN_LAYER)
                done += len(corners)
                if progress is not None:
                    progress(done, total)
            for i in range(n_lines):
                xyz = contours.coords(i)
                closed = bool(contours.closed[i])
                dxf.add_polyline((xyz[:-1] if closed else xyz).tolist(), closed=closed,
                                 layer=CONTOUR_LAYER)  # fmt: skip
                if progress is not None and (i % 256 == 255 or i == n_lines - 1):
                    progress(done + i + 1, total)
        size = os.path.getsize(target.tmp)
    return {
        "driver": "DXF",
        "faces": int(len(faces)),
        "contours": int(n_lines),
        "layers": [TIN_LAYER] + ([CONTOUR_LAYER] if n_lines else []),
        "bytes": int(size),
        "seconds": {"total": time.perf_counter() - t_start},
    }
