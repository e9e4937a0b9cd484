"""Breaklines turned into TIN points and constraint segments (the files are read by
:func:`tinbuild.io.read.lines_in.read_lines`).

Decisions (documented in the README):

- Line vertices become TIN points, after the input points (so ``--duplicates first`` keeps a
  point's z where a line vertex falls on it; line vertices shared by several lines merge).
- z: a line with Z uses its own z (``z_mode="line"``, the default), or the points' surface
  (``z_mode="surface"``). A line without Z always takes the surface: the linear TIN of the
  points alone, interpolated at each vertex (as ArcGIS does for Z-less breaklines).
- Z-less lines have no surface beyond the points' TIN: their parts outside it are cut off at
  its boundary (shapely/GEOS intersection with the hull polygon), with a warning that counts
  the lines cut and dropped. Lines with Z are data: they are kept whole and extend the TIN.
- A breakline file none of whose lines comes near the points (every line outside the points'
  hull, for Z-less lines, or outside their bounding box, for lines with Z) is an error: it is
  almost always a CRS mix-up.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from tinbuild.errors import InputError


@dataclass
class LineSet:
    """The lines of one file: ``lines`` a list of (k, 3) arrays (z NaN where the file has
    none), ``has_z`` per line, the ``kind`` ("hard" / "soft") and the file's CRS.
    ``z_fixed``: the lines keep their own z whatever ``z_mode`` says (the shorelines of
    ``--flatten``, at their water level)."""

    path: str
    kind: str
    lines: list
    has_z: np.ndarray
    crs: object = None
    warnings: list = field(default_factory=list)
    z_fixed: bool = False


def clip_rings(area) -> list:
    """The boundary rings of a clip area as (k, 3) lines with NaN z (they take the surface)."""
    import shapely

    rings = shapely.get_parts(shapely.get_parts(area.boundary))
    out = []
    for ring in rings:
        xy = shapely.get_coordinates(ring)
        out.append(np.column_stack([xy, np.full(len(xy), np.nan)]))
    return out


@dataclass
class Assembled:
    points: np.ndarray  # (N + V, 3): the input points, then the line vertices
    segments: np.ndarray  # (S, 2) rows of ``points``
    kinds: np.ndarray  # (S,) "hard" / "soft"
    warnings: list
    lines_in: int = 0
    lines_cut: int = 0
    lines_dropped: int = 0
    vertices: int = 0


def assemble(points, sets, *, z_mode="line", surface=None, extra_soft=()):
    """Line vertices appended to the points, segments between consecutive vertices.

    ``surface`` is a callable returning the Tin of the points alone (built only when some line
    needs surface z); ``extra_soft`` lines (the --clip boundary) are added as soft lines
    taking the surface z."""
    import shapely

    if z_mode not in ("line", "surface"):
        raise InputError(f"unknown breakline z source {z_mode!r}: use 'line' or 'surface'")
    points = np.asarray(points, dtype=np.float64)
    n = len(points)
    jobs = []  # (line (k, 3), kind, needs surface z, set index)
    for si, s in enumerate(sets):
        for line, hz in zip(s.lines, s.has_z, strict=True):
            jobs.append((line, s.kind, (not hz) or (z_mode == "surface" and not s.z_fixed), si))
    for line in extra_soft:
        jobs.append((line, "soft", True, -1))
    warnings = []
    tin0 = None
    hull = None
    if any(j[2] for j in jobs):
        tin0 = surface()
        hp = tin0.points[tin0.hull_table[:, 1], :2]
        hull = shapely.Polygon(hp)
        shapely.prepare(hull)
    lo = points[:, :2].min(axis=0)
    hi = points[:, :2].max(axis=0)

    near = np.zeros(len(sets), bool)
    out_xyz = []
    segs = []
    kinds = []
    cut = dropped = 0
    at = n
    # the surface z of every vertex that needs it, in one call: the kernel walks from each
    # vertex to the next along the lines instead of from the TIN's first triangle each time
    surface_z = []
    if tin0 is not None:
        needing = [j[0][:, :2] for j in jobs if j[2]]
        if needing:
            flat = tin0.interpolate(np.vstack(needing))
            surface_z = np.split(flat, np.cumsum([len(x) for x in needing])[:-1])
    next_z = iter(surface_z)
    for line, kind, need_surface, si in jobs:
        pieces = [line]
        if need_surface:
            xy = line[:, :2]
            z = next(next_z)
            if np.isnan(z).any():
                geom = shapely.LineString(xy) if len(xy) > 1 else shapely.Point(xy[0])
                inter = shapely.intersection(geom, hull)
                parts = [p for p in shapely.get_parts(inter) if p.geom_type == "LineString"]
                parts = [shapely.get_coordinates(p) for p in parts if not p.is_empty]
                pieces = []
                for pxy in parts:
                    pxy = _pull_ends_inside(tin0, pxy)
                    pz = tin0.interpolate(pxy)
                    ok = ~np.isnan(pz)  # a cut end still outside: dropped
                    if ok.sum() >= 2:
                        pieces.append(np.column_stack([pxy[ok], pz[ok]]))
                if pieces:
                    cut += 1
                else:
                    dropped += 1
            else:
                pieces = [np.column_stack([xy, z])]
            if pieces and si >= 0:
                near[si] = True
        elif si >= 0:
            inside = np.all((line[:, :2] >= lo) & (line[:, :2] <= hi), axis=1)
            if inside.any() or _crosses_box(line[:, :2], lo, hi):
                near[si] = True
        for piece in pieces:
            k = len(piece)
            if k < 2:
                continue
            out_xyz.append(piece)
            segs.append(np.column_stack([np.arange(at, at + k - 1), np.arange(at + 1, at + k)]))
            kinds.append(np.full(k - 1, kind))
            at += k
    for si, s in enumerate(sets):
        if not near[si]:
            raise InputError(
                f"breakline file {s.path}: every line lies outside the points' "
                f"{'TIN' if tin0 is not None else 'extent'} (a different CRS?)"
            )
    if cut or dropped:
        warnings.append(
            f"breaklines without z have no surface beyond the points' TIN: {cut} line(s) cut "
            f"at its edge, {dropped} outside it dropped"
        )
    allpts = np.vstack([points] + out_xyz) if out_xyz else points
    seg = np.vstack(segs) if segs else np.zeros((0, 2), np.int64)
    kind = np.concatenate(kinds) if kinds else np.zeros(0, "<U4")
    return Assembled(
        points=allpts,
        segments=seg,
        kinds=kind,
        warnings=warnings,
        lines_in=len(jobs),
        lines_cut=cut,
        lines_dropped=dropped,
        vertices=at - n,
    )


def _crosses_box(xy, lo, hi) -> bool:
    import shapely

    box = shapely.box(lo[0], lo[1], hi[0], hi[1])
    if len(xy) < 2:
        return False
    return bool(shapely.intersects(shapely.LineString(xy), box))


def _pull_ends_inside(tin, xy):
    """A line cut at the hull boundary may end a rounding error outside it: move such an end
    towards its neighbour by a tiny fraction of the segment until it is inside."""
    xy = np.array(xy, dtype=np.float64)
    if len(xy) < 2:
        return xy
    for end, nb in ((0, 1), (len(xy) - 1, len(xy) - 2)):
        if not np.isnan(tin.interpolate(xy[end : end + 1])[0]):
            continue
        for f in (2.0**-40, 2.0**-30, 2.0**-20):
            q = xy[end] + f * (xy[nb] - xy[end])
            if not np.isnan(tin.interpolate(q[None, :])[0]):
                xy[end] = q
                break
    return xy
